"""The landmark product: parameters → :class:`LandmarkSettings` → tracker; one measurement cloud →
:class:`~face_filter.pipeline.landmark_step.LandmarkStep` (a
:class:`~face_filter.pipeline.step.Step`) → the estimate's CDR bytes + counters.

The landmark filter nodes (``ekf_node``, ``ukf_node``, ``filter_node``), ``face-filter replay`` and
the tests all build their tracker with :func:`make_landmark_tracker` from the settings
:func:`landmark_settings` resolves through the one table :func:`landmark_params`, and run each
message through ``LandmarkStep.process`` (:mod:`face_filter.pipeline.landmark_step`), so a
replayed bag gives the bytes the node publishes.

- ``ekf`` / ``ukf``: :func:`~face_filter.core.filters.make_filter`;
- ``hybrid``: :class:`~face_filter.core.filters.hybrid.HybridFilter` (fast only);
- ``one_euro``: :class:`~face_filter.core.filters.one_euro.OneEuroLandmarks` (no covariance: no
gating,
  no robust or adaptive update, fast only);
- any Kalman type with a gate, a Huber k or an adaptive forgetting factor ≠ 0 is wrapped in
  :class:`~face_filter.core.robust.robust_filter.RobustFilter` (adaptive needs the fast
  implementation). The gate
  is ``gating.probability`` p, a χ²₃ probability, or ``gating.sigmas`` n, robot_localization's
  n-sigma test d² > n², converted as p = P(χ²₃ ≤ n²)
  (``core.robust.robust_filter.sigmas_to_probability``).

Estimate layout: x, y, z, then the position variances ``var_x``, ``var_y``, ``var_z`` (m²,
FLOAT32); header (stamp and frame) copied from the measurement.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from face_filter.core.filters import FILTER_TYPES, make_filter
from face_filter.core.filters.hybrid import SWITCH_TO_EKF_NIS, SWITCH_TO_UKF_NIS, HybridFilter
from face_filter.core.filters.image_depth import ImageDepthConfig, ImageDepthFilter
from face_filter.core.filters.models import MODEL_NAMES, FilterConfig
from face_filter.core.filters.one_euro import OneEuroConfig, OneEuroLandmarks
from face_filter.core.robust.robust_filter import (
    RobustFilter,
    RobustOptions,
    sigmas_to_probability,
)
from face_filter.core.tracker import LandmarkTracker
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
from face_filter.pipeline.image_depth import IMAGE_DEPTH_PARAMS, image_depth_config
from face_filter.pipeline.parameters import Param, SettingsError, grouped, resolve
from face_filter.pipeline.profiles import profile_param

VARIANCE_FIELDS = ("var_x", "var_y", "var_z")
ESTIMATE_FIELDS = ("x", "y", "z", *VARIANCE_FIELDS)
INPUT_TOPIC = "landmarks/measured"
_DEFAULTS = FilterConfig()
_ROBUST = RobustOptions()
_ONE_EURO = OneEuroConfig()


def landmark_params(preset_type: str | None = None) -> tuple[Param, ...]:
    """Every parameter of a landmark filter node; ``preset_type`` (``ekf_node``'s ``ekf``,
    ``ukf_node``'s ``ukf``) is ``filter_type``'s default."""
    d, r, e = _DEFAULTS, _ROBUST, _ONE_EURO
    return (
        Param(
            "filter_type",
            preset_type or "ekf",
            "Filter: 'ekf', 'ukf', 'hybrid' (EKF or UKF step per frame from the NIS) or "
            "'one_euro' (One Euro low-pass, no covariance); preset by ekf_node / ukf_node",
            choices=FILTER_TYPES,
            read_only=True,
            field="filter_type",
        ),
        profile_param(),
        Param(
            "model",
            d.model,
            "Per-landmark motion model (the rigid-head pose models run in head_pose_node)",
            choices=MODEL_NAMES,
            read_only=True,
            field="config.model",
        ),
        *TRACKER_PARAMS,
        Param(
            "measurement_noise_std",
            d.measurement_noise_std,
            "sigma_m, measurement noise std, m (R = sigma_m^2 I)",
            low=0.0,
            high=1.0,
            constraints="not 0 together with process_noise_std",
            field="config.measurement_noise_std",
        ),
        Param(
            "process_noise_std",
            d.process_noise_std,
            "sigma_w, process noise std, m",
            low=0.0,
            high=1.0,
            constraints="not 0 together with measurement_noise_std",
            field="config.process_noise_std",
        ),
        Param(
            "velocity_noise_std",
            d.velocity_noise_std,
            "sigma_v, velocity noise std, m/s (random_walk: Q = (sigma_v^2 dt^2 + sigma_w^2) I; "
            "constant_velocity: initial velocity std)",
            low=0.0,
            high=100.0,
            field="config.velocity_noise_std",
        ),
        Param(
            "acceleration_noise_std",
            d.acceleration_noise_std,
            "sigma_a, white acceleration std, m/s^2 (constant_velocity only)",
            low=0.0,
            high=1000.0,
            field="config.acceleration_noise_std",
        ),
        Param(
            "initial_covariance",
            d.initial_covariance,
            "p0, initial position covariance P0 = p0 I, m^2 (used at the next (re)initialisation)",
            low=0.0,
            high=1.0,
            field="config.initial_covariance",
        ),
        Param(
            "ukf.alpha",
            d.alpha,
            "Merwe sigma-point spread alpha (UKF only)",
            low=1.0e-6,
            high=1.0,
            field="config.alpha",
        ),
        Param(
            "ukf.beta",
            d.beta,
            "Merwe prior-knowledge parameter beta (UKF only; 2 = Gaussian)",
            low=0.0,
            high=10.0,
            field="config.beta",
        ),
        Param(
            "ukf.kappa",
            d.kappa,
            "Merwe secondary scaling kappa (UKF only)",
            low=-2.0,
            high=100.0,
            field="config.kappa",
        ),
        Param(
            "ukf.sqrt_floor",
            d.sqrt_floor,
            "UKF takes sqrt((n+lambda)(P + floor I)); keeps it defined when P -> 0, m^2",
            low=0.0,
            high=1.0e-3,
            field="config.sqrt_floor",
        ),
        Param(
            "gating.probability",
            r.gate_probability,
            "Per-landmark Mahalanobis gate as a chi-square PROBABILITY with 3 dof, not sigmas: a "
            "landmark with d^2 = sum y^2/S > chi2_3^-1(p) is rejected (p = 0.997: d^2 > 13.9; "
            "0.9999: 21.1); 0 = off. robot_localization's *_rejection_threshold is in sigmas "
            "(use gating.sigmas)",
            low=0.0,
            high=0.999999,
            read_only=True,
            constraints="0 = off; not together with gating.sigmas",
            field="robust.gate_probability",
        ),
        Param(
            "gating.sigmas",
            0.0,
            "The same gate in robot_localization's unit: reject when d^2 > n^2, n in sigmas, "
            "i.e. p = P(chi2_3 <= n^2) (3 sigmas = p 0.971, not 0.997); 0 = off",
            low=0.0,
            high=5.0,
            read_only=True,
            constraints="0 = off; not together with gating.probability",
            field="gate.sigmas",
        ),
        Param(
            "gating.reacquire_frames",
            r.reacquire_frames,
            "A landmark rejected this many frames in a row restarts from the measurement, frames",
            low=1,
            high=1000,
            read_only=True,
            field="robust.reacquire_frames",
        ),
        Param(
            "gating.max_fraction",
            r.gate_max_fraction,
            "No gating in a frame where more than this fraction of the tracked landmarks, and "
            "more than one, fail (a manoeuvre, not outliers), in (0, 1]",
            low=1.0e-3,
            high=1.0,
            read_only=True,
            field="robust.gate_max_fraction",
        ),
        Param(
            "robust.huber_k",
            r.huber_k,
            "Huber IRLS update: landmarks whose RMS per-axis residual exceeds k sigma_m get "
            "R/w, w = k/e; k in sigmas; 0 = off (1.5 measured in docs/results/ROBUSTNESS.md)",
            low=0.0,
            high=100.0,
            read_only=True,
            field="robust.huber_k",
        ),
        Param(
            "robust.iterations",
            r.robust_iterations,
            "Huber IRLS iterations per update",
            low=1,
            high=100,
            read_only=True,
            field="robust.robust_iterations",
        ),
        Param(
            "adaptive.forgetting",
            r.adaptive_forgetting,
            "Innovation-based adaptive R/Q: forgetting factor lambda per frame (memory ~ "
            "1/lambda frames); 0 = off; needs implementation 'fast'",
            low=0.0,
            high=1.0,
            read_only=True,
            field="robust.adaptive_forgetting",
        ),
        Param(
            "adaptive.r_min_scale",
            r.adaptive_r_min_scale,
            "Adaptive R-hat is at least this times sigma_m^2, dimensionless",
            low=1.0e-6,
            high=1.0e6,
            read_only=True,
            field="robust.adaptive_r_min_scale",
        ),
        Param(
            "adaptive.max_inflation",
            r.adaptive_max_inflation,
            "Adaptive Q: the prior covariance is inflated by at most this factor, dimensionless",
            low=1.0,
            high=1.0e6,
            read_only=True,
            field="robust.adaptive_max_inflation",
        ),
        Param(
            "hybrid.switch_to_ekf_nis",
            SWITCH_TO_EKF_NIS,
            "hybrid only: take the EKF step when the prior's mean NIS per degree of freedom "
            "exceeds this (1 = consistent), dimensionless",
            low=1.0e-6,
            high=1.0e6,
            constraints="> hybrid.switch_to_ukf_nis",
            field="hybrid.switch_to_ekf_nis",
        ),
        Param(
            "hybrid.switch_to_ukf_nis",
            SWITCH_TO_UKF_NIS,
            "hybrid only: back to the UKF step when the mean NIS per dof falls below this "
            "(the band between the two is the hysteresis), dimensionless",
            low=1.0e-6,
            high=1.0e6,
            constraints="< hybrid.switch_to_ekf_nis",
            field="hybrid.switch_to_ukf_nis",
        ),
        Param(
            "one_euro.min_cutoff",
            e.min_cutoff_hz,
            "one_euro only: cutoff frequency at rest, Hz (lower = smoother, more lag)",
            low=1.0e-6,
            high=1.0e4,
            field="one_euro.min_cutoff_hz",
        ),
        Param(
            "one_euro.beta",
            e.beta,
            "one_euro only: cutoff increase with speed, Hz per (m/s), or per (face size/s) with "
            "one_euro.scale_by_face_size (higher = less lag when moving)",
            low=0.0,
            high=1.0e6,
            field="one_euro.beta",
        ),
        Param(
            "one_euro.d_cutoff",
            e.d_cutoff_hz,
            "one_euro only: cutoff of the speed estimate's low-pass, Hz",
            low=1.0e-6,
            high=1.0e4,
            field="one_euro.d_cutoff_hz",
        ),
        Param(
            "one_euro.scale_by_face_size",
            e.scale_by_face_size,
            "one_euro only: MediaPipe-style speed in face sizes/s (face size = mean of the "
            "cloud's x and y extents), so one beta fits near and far faces",
            field="one_euro.scale_by_face_size",
        ),
        *IMAGE_DEPTH_PARAMS,
        *INPUT_PARAMS,
        *DIAGNOSTICS_PARAMS,
        *QOS_PARAMS,
        *face_params(INPUT_TOPIC, pose=False),
    )


@dataclass(frozen=True)
class HybridBand:
    """The HybridFilter's hysteresis band: 0 < ``switch_to_ukf_nis`` < ``switch_to_ekf_nis``."""

    switch_to_ekf_nis: float = SWITCH_TO_EKF_NIS
    switch_to_ukf_nis: float = SWITCH_TO_UKF_NIS


@dataclass(frozen=True)
class LandmarkSettings:
    """Everything a landmark filter node runs with, typed (fields documented by
    :func:`landmark_params`); ``parameters`` holds the resolved ``{name: value}`` it was built
    from, for live changes (:meth:`changed`)."""

    filter_type: str
    implementation: str
    n_landmarks: int
    config: FilterConfig
    timing: TrackerTiming
    robust: RobustOptions
    hybrid: HybridBand
    one_euro: OneEuroConfig
    image_depth: ImageDepthConfig | None  # None: coordinates 'cartesian'
    input: InputSettings
    node: NodeSettings
    faces: FaceSettings
    parameters: Mapping[str, Any] = field(repr=False)

    @property
    def model(self) -> str:
        return self.config.model

    @property
    def input_topic(self) -> str:
        """The measurement topic (relative), as the head-pose settings name theirs."""
        return INPUT_TOPIC

    def changed(self, changes: Mapping[str, Any]) -> LandmarkSettings:
        """These settings with some parameters changed (a live ``ros2 param set``); SettingsError
        naming the parameter if the result is invalid."""
        return landmark_settings({**self.parameters, **changes}, self.parameters["filter_type"])


def landmark_settings(
    values: Mapping[str, Any], preset_type: str | None = None
) -> LandmarkSettings:
    """The settings of :func:`landmark_params` ``(preset_type)`` with ``values`` (``{parameter
    name: value}``; names it does not declare are ignored). SettingsError, one line naming the
    parameter, for any value or combination that builds no tracker."""
    table = landmark_params(preset_type)
    resolved = resolve(table, values)
    filter_type, implementation = resolved["filter_type"], resolved["implementation"]
    if preset_type and filter_type != preset_type:
        raise SettingsError(
            f"invalid parameter 'filter_type' = {filter_type!r}: {preset_type}_node runs "
            f"{preset_type!r}; use filter_node to choose"
        )
    robust = _robust_options(table, resolved)
    hybrid = HybridBand(**grouped(table, resolved, "hybrid"))
    if not 0 < hybrid.switch_to_ukf_nis < hybrid.switch_to_ekf_nis:
        raise SettingsError(
            f"need 0 < hybrid.switch_to_ukf_nis (= {hybrid.switch_to_ukf_nis}) < "
            f"hybrid.switch_to_ekf_nis (= {hybrid.switch_to_ekf_nis}): the hysteresis band"
        )
    if filter_type in ("hybrid", "one_euro") and implementation != "fast":
        raise SettingsError(
            f"invalid parameter 'implementation' = {implementation!r}: filter_type "
            f"{filter_type!r} exists only as 'fast'"
        )
    if filter_type == "one_euro" and robust.enabled:
        raise SettingsError(
            "gating.*, robust.huber_k and adaptive.forgetting need a Kalman filter's variances; "
            "filter_type 'one_euro' has none (set them to 0, or use ekf/ukf/hybrid)"
        )
    if robust.adaptive_forgetting and implementation != "fast":
        raise SettingsError(
            "adaptive.forgetting needs implementation 'fast' (it scales the batched covariance)"
        )
    image_depth = None
    lag = resolved["fixed_lag_frames"]
    if lag and (resolved["coordinates"] != "image_depth" or filter_type == "one_euro"):
        raise SettingsError(
            f"invalid parameter 'fixed_lag_frames' = {lag}: the fixed-lag smoother runs with "
            "coordinates 'image_depth' (ekf, ukf, hybrid)"
        )
    if resolved["coordinates"] == "image_depth" and filter_type != "one_euro":  # no model
        if robust.enabled or implementation != "fast":
            raise SettingsError(
                "invalid parameter 'coordinates' = 'image_depth': it runs with implementation "
                "'fast' and no gating.*, robust.huber_k or adaptive.forgetting"
            )
        image_depth = image_depth_config(grouped(table, resolved, "image_depth"), lag)
    config = grouped(table, resolved, "config")
    if config["measurement_noise_std"] == 0.0 and config["process_noise_std"] == 0.0:
        raise SettingsError(
            "measurement_noise_std and process_noise_std cannot both be 0: with Q = R = 0 "
            "the first update sets P = 0 and the next S = H P Hᵀ + R = 0 is singular"
        )
    return LandmarkSettings(
        filter_type=filter_type,
        implementation=implementation,
        n_landmarks=resolved["n_landmarks"],
        config=FilterConfig(**config),
        robust=robust,
        hybrid=hybrid,
        one_euro=OneEuroConfig(**grouped(table, resolved, "one_euro")),
        image_depth=image_depth,
        parameters=resolved,
        **shared_groups(table, resolved),
    )


def _robust_options(table, resolved: Mapping[str, Any]) -> RobustOptions:
    """RobustOptions from the ``gating.*``, ``robust.*``, ``adaptive.*`` rows; the gate in one unit
    only (``gating.probability`` or ``gating.sigmas``)."""
    options = grouped(table, resolved, "robust")
    sigmas = resolved["gating.sigmas"]
    if options["gate_probability"] and sigmas:
        raise SettingsError(
            f"set gating.probability (= {options['gate_probability']}) or gating.sigmas "
            f"(= {sigmas}), not both: they are two units for one gate"
        )
    if sigmas:
        options["gate_probability"] = sigmas_to_probability(sigmas)
    return RobustOptions(**options)


def make_landmark_tracker(settings: LandmarkSettings) -> LandmarkTracker:
    """The tracker of ``settings`` (module docstring)."""
    n = settings.n_landmarks
    if settings.image_depth is not None:  # linear in its coordinates: one filter for every kind
        lag = settings.parameters.get("fixed_lag_frames", 0)
        return settings.timing.tracker(
            ImageDepthFilter(settings.image_depth, n, settings.filter_type, lag)
        )
    if settings.filter_type == "one_euro":
        landmark_filter = OneEuroLandmarks(settings.one_euro, n)
    elif settings.filter_type == "hybrid":
        landmark_filter = HybridFilter(
            settings.config,
            n,
            switch_to_ekf_nis=settings.hybrid.switch_to_ekf_nis,
            switch_to_ukf_nis=settings.hybrid.switch_to_ukf_nis,
        )
    else:
        landmark_filter = make_filter(
            settings.filter_type,
            settings.config,
            n,
            settings.implementation,
            shared_covariance=settings.implementation == "fast",
        )
    if settings.robust.enabled:
        landmark_filter = RobustFilter(landmark_filter, settings.robust)
    return settings.timing.tracker(landmark_filter)
