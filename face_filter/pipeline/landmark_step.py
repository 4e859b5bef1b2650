"""The landmark product's step: one measurement cloud → :class:`LandmarkStep` → the estimate's CDR
on ``landmarks/filtered`` + counters (settings and tracker: :mod:`face_filter.pipeline.landmarks`).

Estimate layout: x, y, z, then the position variances ``var_x``, ``var_y``, ``var_z`` (m²,
FLOAT32); header (stamp and frame) copied from the measurement (with ``fixed_lag_frames`` L, from
the measurement L frames back that the smoothed estimate answers).
"""

from __future__ import annotations

from collections.abc import Set
from typing import Any

import numpy as np

from face_filter.core.filters import LandmarkFilter
from face_filter.core.filters.hybrid import HybridFilter
from face_filter.core.filters.image_depth import ImageDepthFilter
from face_filter.core.filters.one_euro import OneEuroLandmarks
from face_filter.core.robust.robust_filter import RobustFilter
from face_filter.core.tracker import LandmarkTracker
from face_filter.io.pointcloud import cloud_stamp_ns
from face_filter.io.pointcloud_cdr import float32_cloud_cdr
from face_filter.pipeline.common import DEFAULT_MAX_ABS_COORDINATE_M, FrameRule, decode_points
from face_filter.pipeline.image_depth import LaggedAnswers
from face_filter.pipeline.landmarks import (
    ESTIMATE_FIELDS,
    LandmarkSettings,
    make_landmark_tracker,
)
from face_filter.pipeline.step import Output, StepResult

OUTPUT_TOPIC = "landmarks/filtered"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"


def apply_live(tracker: LandmarkTracker, settings: LandmarkSettings) -> None:
    """Push the live settings into a running tracker: the config (Kalman types), the One Euro
    options or the hybrid band, and the time rules."""
    landmark_filter = tracker.filter
    if isinstance(landmark_filter, OneEuroLandmarks):
        landmark_filter.set_config(settings.one_euro)
    elif isinstance(landmark_filter, ImageDepthFilter):
        landmark_filter.set_config(settings.image_depth)
    else:
        landmark_filter.set_config(settings.config)
    core = landmark_filter.inner if isinstance(landmark_filter, RobustFilter) else landmark_filter
    if isinstance(core, HybridFilter):
        core.set_thresholds(
            switch_to_ekf_nis=settings.hybrid.switch_to_ekf_nis,
            switch_to_ukf_nis=settings.hybrid.switch_to_ukf_nis,
        )
    settings.timing.apply(tracker)


def filter_counters(landmark_filter: Any) -> dict[str, str]:
    """Counters the filter keeps cheaply, for /diagnostics: landmark-updates the gate rejected and
    restarted (RobustFilter), hybrid face-frames in UKF mode, their fraction, and mode switches.
    Empty for a filter that keeps none."""
    counters = {}
    if isinstance(landmark_filter, RobustFilter):
        counters["gated_landmarks"] = str(landmark_filter.gated_total)
        counters["gate_restarts"] = str(landmark_filter.restarted_total)
        landmark_filter = landmark_filter.inner
    if isinstance(landmark_filter, HybridFilter):
        steps = landmark_filter.steps
        counters["hybrid_ukf_steps"] = str(landmark_filter.ukf_steps)
        counters["hybrid_ukf_fraction"] = (
            repr(landmark_filter.ukf_steps / steps) if steps else "nan"
        )
        counters["hybrid_switches"] = str(landmark_filter.switches)
    return counters


def estimate_cdr(landmark_filter: LandmarkFilter, header: Any) -> bytes:
    """The filter's positions (m) and position variances (m²) as PointCloud2 CDR bytes with
    ``header``'s stamp and frame_id (an rclpy Header or a parsed ``CdrHeader``), written directly:
    positions and variances go into one float32 buffer by two block copies."""
    return estimate_cdr_of(landmark_filter.positions, landmark_filter.position_variances, header)


def estimate_cdr_of(positions: np.ndarray, variances: np.ndarray, header: Any) -> bytes:
    """``estimate_cdr`` of positions (N, 3) m and their variances (N, 3) m² already computed."""
    buffer = np.empty((positions.shape[0], len(ESTIMATE_FIELDS)), dtype="<f4")
    buffer[:, :3] = positions
    buffer[:, 3:] = variances
    return float32_cloud_cdr(
        buffer, ESTIMATE_FIELDS, header.stamp.sec, header.stamp.nanosec, header.frame_id
    )


def _stamp_ns(header: Any) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def track_points(
    tracker: LandmarkTracker, z_m: np.ndarray, msg: Any, frame_mismatch: str = "", lagged=None
) -> StepResult:
    """``tracker.process`` the decoded ``z_m`` of ``msg`` at its stamp, and encode the answer as
    the one output on :data:`OUTPUT_TOPIC` (``lagged``, a ``pipeline.image_depth.LaggedAnswers``:
    the fixed-lag answer to the measurement L frames back, with its header, or nothing yet; no
    output either for a message dropped as stale)."""
    stamp_ns = cloud_stamp_ns(msg)
    outcome = tracker.process(z_m, stamp_ns)
    if not outcome.has_estimate:
        return StepResult(outcome, frame_mismatch=frame_mismatch)
    if lagged is None:
        estimate = estimate_cdr(tracker.filter, msg.header)
        return StepResult(outcome, (Output(OUTPUT_TOPIC, estimate, stamp_ns),), frame_mismatch)
    answer = lagged.answer(tracker.filter, outcome.status, msg.header)
    if answer is None:
        return StepResult(outcome, frame_mismatch=frame_mismatch)
    output = Output(OUTPUT_TOPIC, estimate_cdr_of(*answer), _stamp_ns(answer[2]))
    return StepResult(outcome, (output,), frame_mismatch)


def track_cloud(
    tracker: LandmarkTracker,
    msg: Any,
    n_landmarks: int,
    max_abs_coordinate_m: float = DEFAULT_MAX_ABS_COORDINATE_M,
) -> StepResult:
    """One measurement cloud through a bare ``tracker`` (no settings, no frame rule): the
    decoding and encoding of :meth:`LandmarkStep.process`. MalformedCloudError before the tracker
    is touched."""
    return track_points(tracker, decode_points(msg, n_landmarks, max_abs_coordinate_m), msg)


class LandmarkStep:
    """One face's landmark filter (a :class:`~face_filter.pipeline.step.Step`): measurement cloud
    in, the estimate's CDR on ``landmarks/filtered`` out.

    ``process(msg)`` takes a parsed cloud (``io.pointcloud_cdr.CdrPointCloud2``, or any object
    with a PointCloud2's fields), decodes it under the input contract
    (``pipeline.common.decode_points``), runs ``tracker.process`` and encodes the answer. A
    malformed message raises MalformedCloudError before the tracker is touched.

    Examples
    --------
    >>> settings = landmark_settings({})
    >>> step = LandmarkStep(make_landmark_tracker(settings), settings)
    """

    def __init__(self, tracker: LandmarkTracker, settings: LandmarkSettings) -> None:
        self.tracker = tracker
        self.settings = settings
        self.frame_rule = FrameRule(settings.input)
        lag = settings.parameters.get("fixed_lag_frames", 0)
        self.lagged = LaggedAnswers(lag) if lag else None

    @classmethod
    def build(cls, settings: LandmarkSettings, camera=None) -> LandmarkStep:
        """A step with a new tracker of ``settings`` (``camera``: for the interface; the landmark
        filters need none)."""
        return cls(make_landmark_tracker(settings), settings)

    def outputs(self) -> dict[str, str]:
        """The one output: the estimate cloud."""
        return {OUTPUT_TOPIC: CLOUD_TYPE}

    def landmark_tracker(self) -> LandmarkTracker:
        return self.tracker

    def process(self, msg: Any, wanted: Set[str] | None = None) -> StepResult:
        """One measurement (the class docstring); ``wanted`` is accepted for the interface and
        ignored: the one output is what the step exists for."""
        s = self.settings
        z_m = decode_points(msg, s.n_landmarks, s.input.max_abs_coordinate_m)
        frame_mismatch = self.frame_rule.check(msg.header.frame_id)
        return track_points(self.tracker, z_m, msg, frame_mismatch, self.lagged)

    def update_settings(self, settings: LandmarkSettings) -> None:
        """A live change: the new settings into the running tracker."""
        self.settings = settings
        apply_live(self.tracker, settings)

    def counters(self) -> dict[str, str]:
        """:func:`filter_counters` of this face's filter."""
        return filter_counters(self.tracker.filter)
