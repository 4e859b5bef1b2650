"""pipeline.landmarks: parameters → settings → tracker, and the measurement → estimate step that
the landmark filter nodes and replay share."""

import numpy as np
import pytest
from pipeline_helpers import filter_measurement
from sensor_msgs.msg import PointCloud2

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.tracker import DROPPED_STALE, INITIALIZED, UPDATED, LandmarkTracker
from face_filter.io.pointcloud import MalformedCloudError, cloud_to_points, landmarks_to_cloud
from face_filter.pipeline.landmarks import (
    LandmarkStep,
    estimate_cdr,
    landmark_settings,
    make_landmark_tracker,
)
from face_filter.pipeline.parameters import SettingsError

N = 54
FIELDS = ("x", "y", "z", "var_x", "var_y", "var_z")


def _tracker() -> LandmarkTracker:
    return LandmarkTracker(make_filter("ukf", FilterConfig(), N))


def _measurement(k: int, stamp_ns: int):
    z = np.random.default_rng(k).normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    return landmarks_to_cloud(z, stamp_ns, "cam")


def test_estimate_keeps_header_and_equals_a_direct_tracker_run():
    tracker, oracle = _tracker(), _tracker()
    for k, stamp_ns in enumerate([10**9, 10**9 + 33_333_333]):
        msg = _measurement(k, stamp_ns)
        outcome, estimate = filter_measurement(tracker, msg, N)
        oracle.process(cloud_to_points(msg), stamp_ns)
        assert outcome.status == (INITIALIZED if k == 0 else UPDATED)
        assert estimate.header.stamp == msg.header.stamp and estimate.header.frame_id == "cam"
        expected = np.hstack([oracle.filter.positions, oracle.filter.position_variances]).astype(
            np.float32
        )
        np.testing.assert_array_equal(
            cloud_to_points(estimate, FIELDS).astype(np.float32), expected
        )


def test_stale_message_gives_no_estimate_and_malformed_leaves_state_alone():
    tracker = _tracker()
    filter_measurement(tracker, _measurement(0, 2 * 10**9), N)
    outcome, estimate = filter_measurement(tracker, _measurement(1, 2 * 10**9), N)
    assert outcome.status == DROPPED_STALE and estimate is None
    before = tracker.filter.x.copy()
    bad = _measurement(2, 3 * 10**9)
    bad.data = bad.data[:-4]
    with pytest.raises(MalformedCloudError):
        filter_measurement(tracker, bad, N)
    np.testing.assert_array_equal(tracker.filter.x, before)
    assert tracker.last_stamp_ns == 2 * 10**9


def test_settings_map_parameter_names_to_fields_and_ignore_others():
    settings = landmark_settings(
        {"ukf.alpha": 0.5, "measurement_noise_std": 0.002, "qos_depth": 5, "other": 1}
    )
    assert (settings.config.alpha, settings.config.measurement_noise_std) == (0.5, 0.002)
    assert settings.node.qos_depth == 5
    with pytest.raises(SettingsError, match="'model' = 'nope'"):
        landmark_settings({"model": "nope"})


@pytest.mark.parametrize(
    "values, words",
    [
        ({"ukf.alpha": 2.0}, ["'ukf.alpha' = 2.0", "[1e-06, 1.0]"]),
        ({"ukf.alpha": 1.0 + 5e-7}, ["'ukf.alpha'", "[1e-06, 1.0]"]),
        ({"one_euro.beta": -1.0}, ["'one_euro.beta'"]),
        ({"dt": 1}, ["'dt' = 1", "got int"]),
        ({"gating.probability": 0.9, "gating.sigmas": 3.0}, ["gating.probability", "not both"]),
        ({"filter_type": "ukf"}, ["'filter_type'", "ekf_node"]),
    ],
)
def test_errors_name_the_parameter_as_typed(values, words):
    with pytest.raises(SettingsError) as error:
        landmark_settings(values, "ekf")
    assert all(w in str(error.value) for w in words), str(error.value)


def test_a_coordinate_beyond_the_bound_is_malformed_and_leaves_the_state():
    step = LandmarkStep.build(landmark_settings({}))
    step.process(_measurement(0, 10**9))
    before = step.tracker.filter.x.copy()
    z = cloud_to_points(_measurement(1, 2 * 10**9))
    z[3, 2] = 3e38
    with pytest.raises(MalformedCloudError, match="max_abs_coordinate_m"):
        step.process(landmarks_to_cloud(z, 2 * 10**9, "cam"))
    np.testing.assert_array_equal(step.tracker.filter.x, before)
    unbounded = LandmarkStep.build(landmark_settings({"max_abs_coordinate_m": 0.0}))
    assert unbounded.process(landmarks_to_cloud(z, 2 * 10**9, "cam")).estimate is not None


@pytest.mark.parametrize("rule, rejected", [("warn", False), ("reject", True), ("ignore", False)])
def test_a_measurement_in_another_frame_is_warned_or_rejected(rule, rejected):
    step = LandmarkStep.build(landmark_settings({"frame_check": rule}))
    assert step.process(_measurement(0, 10**9)).frame_mismatch == ""
    other = landmarks_to_cloud(cloud_to_points(_measurement(1, 2 * 10**9)), 2 * 10**9, "")
    if rejected:
        with pytest.raises(MalformedCloudError, match="frame_id ''"):
            step.process(other)
        return
    output = step.process(other)
    assert output.estimate is not None
    assert bool(output.frame_mismatch) == (rule == "warn")


def test_padded_rows_are_malformed_on_the_filter_input():
    """docs/DESIGN.md: data length ≠ width·height·point_step is malformed, even if row_step
    accounts for it."""
    import numpy as np
    import pytest

    from face_filter.core.filters import make_filter
    from face_filter.core.filters.models import FilterConfig
    from face_filter.core.tracker import LandmarkTracker
    from face_filter.io.pointcloud import MalformedCloudError, landmarks_to_cloud

    msg = landmarks_to_cloud(np.full((4, 3), 0.5), 1_000, "camera_optical_frame")
    msg.row_step += 4
    msg.data = bytes(msg.data) + b"\0\0\0\0"
    tracker = LandmarkTracker(make_filter("ekf", FilterConfig(), 4))
    with pytest.raises(MalformedCloudError, match="width·height·point_step"):
        filter_measurement(tracker, msg, 4)
    assert tracker.last_stamp_ns is None


def test_make_tracker_applies_every_tracker_parameter():
    values = {
        "n_landmarks": 7,
        "implementation": "fast",
        "dt": 0.01,
        "reset_jump_s": 2.0,
        "max_gap_s": 0.3,
    }
    tracker = make_landmark_tracker(landmark_settings(values))
    assert tracker.filter.positions.shape == (7, 3)
    assert (tracker.dt_s, tracker.reset_jump_s, tracker.max_gap_s) == (0.01, 2.0, 0.3)


def test_the_cdr_path_gives_the_typed_path_s_estimates_and_errors():
    from rclpy.serialization import deserialize_message, serialize_message

    from face_filter.io.pointcloud_cdr import parse_pointcloud2
    from face_filter.pipeline.landmarks import track_cloud

    def filter_measurement_cdr(tracker, cdr, n):
        output = track_cloud(tracker, parse_pointcloud2(cdr), n)
        return output.outcome, output.estimate

    typed, raw = _tracker(), _tracker()
    for k, stamp_ns in enumerate(
        [10**9, 10**9 + 33_333_333, 10**9 + 33_333_333, 10**9 + 66_666_667]
    ):
        msg = _measurement(k, stamp_ns)
        typed_outcome, typed_estimate = filter_measurement(typed, msg, N)
        raw_outcome, raw_estimate = filter_measurement_cdr(raw, serialize_message(msg), N)
        assert raw_outcome.status == typed_outcome.status
        if typed_estimate is None:
            assert raw_estimate is None
            continue
        parsed = parse_pointcloud2(raw_estimate)
        assert (parsed.header.stamp.sec, parsed.header.stamp.nanosec, parsed.header.frame_id) == (
            typed_estimate.header.stamp.sec,
            typed_estimate.header.stamp.nanosec,
            "cam",
        )
        np.testing.assert_array_equal(
            cloud_to_points(parsed, FIELDS), cloud_to_points(typed_estimate, FIELDS)
        )
        assert (
            deserialize_message(raw_estimate, PointCloud2) == typed_estimate
        )  # every field, data bytes
    before = raw.filter.x.copy()
    with pytest.raises(MalformedCloudError):
        filter_measurement_cdr(raw, serialize_message(_measurement(9, 2 * 10**9))[:-5], N)
    np.testing.assert_array_equal(raw.filter.x, before)


@pytest.mark.parametrize("hidden", [(), (0,), (0, 3, 6)])
def test_estimate_cdr_equals_the_typed_estimate_with_unknown_landmarks(hidden):
    """NaN positions (never seen) clear is_dense on both paths; the bytes decode to the same
    message."""
    from rclpy.serialization import deserialize_message

    tracker = _tracker()
    z = _measurement(0, 10**9)
    points = cloud_to_points(z)
    points[list(hidden)] = np.nan
    tracker.process(points, 10**9)
    typed = landmarks_to_cloud(
        tracker.filter.positions,
        z.header.stamp,
        z.header.frame_id,
        {n: tracker.filter.position_variances[:, i] for i, n in enumerate(FIELDS[3:])},
    )
    assert typed.is_dense == (not hidden)
    assert deserialize_message(estimate_cdr(tracker.filter, z.header), PointCloud2) == typed


def test_estimate_cdr_refuses_infinite_positions_like_the_typed_path():
    from types import SimpleNamespace

    positions = np.zeros((N, 3))
    positions[2, 1] = np.inf
    landmark_filter = SimpleNamespace(positions=positions, position_variances=np.ones((N, 3)))
    header = _measurement(0, 10**9).header
    with pytest.raises(ValueError, match="Inf"):
        estimate_cdr(landmark_filter, header)
    with pytest.raises(ValueError, match="Inf"):
        landmarks_to_cloud(positions, header.stamp, header.frame_id)
