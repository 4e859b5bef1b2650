"""One landmark measurement message → tracker → estimate PointCloud2, shared by node and replay.

The filter node (:mod:`face_filter.nodes.filter_node`) and offline replay
(:mod:`face_filter.experiments.replay`) both call :func:`filter_measurement`, and both turn ROS
parameters into a :class:`~face_filter.core.models.FilterConfig` through :data:`CONFIG_FIELDS`,
so a bag replayed offline gives the bytes the live node publishes for the same input.

Estimate layout (DESIGN › Landmark messages): x, y, z, then the position variances ``var_x``,
``var_y``, ``var_z`` (m², FLOAT32); header (stamp and frame) copied from the measurement.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sensor_msgs.msg import PointCloud2

from face_filter.core.filters import LandmarkFilter, make_filter
from face_filter.core.models import FilterConfig
from face_filter.core.tracker import LandmarkTracker, TrackOutcome
from face_filter.io.pointcloud import MalformedCloudError, cloud_stamp_ns, cloud_to_points, landmarks_to_cloud
from face_filter.io.pointcloud_cdr import parse_pointcloud2, pointcloud2_cdr

VARIANCE_FIELDS = ("var_x", "var_y", "var_z")
# Filter node parameter -> FilterConfig field, for the parameters that shape the filter.
CONFIG_FIELDS = {
    "model": "model",
    "measurement_noise_std": "measurement_noise_std",
    "process_noise_std": "process_noise_std",
    "velocity_noise_std": "velocity_noise_std",
    "acceleration_noise_std": "acceleration_noise_std",
    "initial_covariance": "initial_covariance",
    "ukf.alpha": "alpha",
    "ukf.beta": "beta",
    "ukf.kappa": "kappa",
    "ukf.sqrt_floor": "sqrt_floor",
}
# Filter node parameter -> LandmarkTracker attribute (s).
TRACKER_FIELDS = {"dt": "dt_s", "reset_jump_s": "reset_jump_s", "max_gap_s": "max_gap_s"}


def config_from_parameters(values: Mapping[str, Any], base: FilterConfig) -> FilterConfig:
    """``base`` with the filter fields among the node parameters ``values`` changed.

    Other names in ``values`` are ignored; raises ValueError if the result is not a valid config.
    """
    changes = {CONFIG_FIELDS[name]: value for name, value in values.items() if name in CONFIG_FIELDS}
    return base.with_changes(**changes)


def make_tracker(filter_type: str, config: FilterConfig, values: Mapping[str, Any]) -> LandmarkTracker:
    """The tracker a filter node builds: ``filter_type`` with ``config``, and from its parameters
    ``values`` the ``n_landmarks``, ``implementation`` and every :data:`TRACKER_FIELDS` entry."""
    landmark_filter = make_filter(filter_type, config, values["n_landmarks"], values["implementation"])
    return LandmarkTracker(landmark_filter, **{attribute: float(values[name])
                                               for name, attribute in TRACKER_FIELDS.items()})


def estimate_cloud(landmark_filter: LandmarkFilter, header: Any) -> PointCloud2:
    """The filter's positions (m) and position variances (m²) as PointCloud2 with ``header``'s
    stamp and frame_id."""
    return landmarks_to_cloud(landmark_filter.positions, header.stamp, header.frame_id, _variance_fields(landmark_filter))


def estimate_cdr(landmark_filter: LandmarkFilter, header: Any) -> bytes:
    """:func:`estimate_cloud` as CDR bytes, written directly (no rclpy message)."""
    return pointcloud2_cdr(landmark_filter.positions, header.stamp.sec, header.stamp.nanosec, header.frame_id,
                           _variance_fields(landmark_filter))


def _variance_fields(landmark_filter: LandmarkFilter) -> dict[str, Any]:
    """``var_x``, ``var_y``, ``var_z``: the diagonal of each landmark's position covariance, m²."""
    variances = landmark_filter.position_variances
    return {name: variances[:, axis] for axis, name in enumerate(VARIANCE_FIELDS)}


def _require_unpadded(msg: Any) -> None:
    """DESIGN › Semantics: a landmark message whose data length ≠ width·height·point_step is
    malformed. The generic decoder also reads padded rows (row_step > point_step·width, valid
    PointCloud2 from other tools, e.g. in bags); the filter's input contract does not."""
    expected = msg.width * msg.height * msg.point_step
    if len(msg.data) != expected:
        raise MalformedCloudError(f"data has {len(msg.data)} bytes, expected width·height·point_step = {expected} "
                                  f"(padded rows are not accepted on landmarks/measured)")


def _track(tracker: LandmarkTracker, msg: Any, n_landmarks: int) -> TrackOutcome:
    """Decode and check one measurement cloud, then ``tracker.process`` it. A malformed message
    raises :class:`~face_filter.io.pointcloud.MalformedCloudError` before the tracker is touched,
    so the state is unchanged."""
    z_m = cloud_to_points(msg, expected_count=n_landmarks)
    _require_unpadded(msg)
    return tracker.process(z_m, cloud_stamp_ns(msg))


def filter_measurement(tracker: LandmarkTracker, msg: Any,
                       n_landmarks: int) -> tuple[TrackOutcome, PointCloud2 | None]:
    """Decode one measurement cloud, ``tracker.process`` it, encode the answer.

    Returns the outcome and the estimate (None when the message was dropped as stale); a
    malformed message raises MalformedCloudError and leaves the state unchanged.
    """
    outcome = _track(tracker, msg, n_landmarks)
    return outcome, estimate_cloud(tracker.filter, msg.header) if outcome.has_estimate else None


def filter_measurement_cdr(tracker: LandmarkTracker, cdr: bytes,
                           n_landmarks: int) -> tuple[TrackOutcome, bytes | None]:
    """:func:`filter_measurement` on serialized bytes, as the filter node runs it: the CDR of one
    measurement cloud in, the CDR of the estimate out, no rclpy message in between
    (:mod:`face_filter.io.pointcloud_cdr`). Same checks, same errors, same numbers."""
    msg = parse_pointcloud2(cdr)
    outcome = _track(tracker, msg, n_landmarks)
    return outcome, estimate_cdr(tracker.filter, msg.header) if outcome.has_estimate else None
