"""A header stamp whose nanosec is outside [0, 1e9) is malformed on every input that reads stamps:
the landmark step (typed and CDR paths), the head-pose step (clouds and hri FacialLandmarks) and
the evaluator's decoder. It was taken as it is (sec·1e9 + nanosec, up to 4.3 s ahead), and the
next valid frame was then dropped as stale; now it is rejected before any state changes."""

from __future__ import annotations

import numpy as np
import pytest
from hri_msgs.msg import FacialLandmarks, NormalizedPointOfInterest2D
from pipeline_helpers import filter_measurement
from rclpy.serialization import serialize_message

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.geometry.rotations import exp_quat, matrix_from_quat
from face_filter.core.tracker import INITIALIZED, UPDATED, LandmarkTracker
from face_filter.data.face_model import synthetic_face_model
from face_filter.io.pointcloud import MalformedCloudError, cloud_stamp_ns, landmarks_to_cloud
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.pipeline.head_pose import HeadPoseStep, head_pose_settings
from face_filter.pipeline.landmarks import track_cloud

N = 54
T0_S = 1_700_000_000
BAD_NANOSEC = [10**9, 10**9 + 1, 1_500_000_000, 2**32 - 1]  # the wire's uint32 holds them all
GOOD_NANOSEC = [0, 1, 999_999_999]


def cloud(k: int, sec: int, nanosec: int, points: np.ndarray | None = None):
    if points is None:
        points = np.random.default_rng(k).normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    msg = landmarks_to_cloud(points, 0, "cam")
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


@pytest.mark.parametrize("nanosec", GOOD_NANOSEC)
def test_a_valid_nanosec_is_read_exactly_on_both_decoders(nanosec):
    msg = cloud(0, T0_S, nanosec)
    expected = T0_S * 10**9 + nanosec
    assert cloud_stamp_ns(msg) == expected
    assert cloud_stamp_ns(parse_pointcloud2(serialize_message(msg))) == expected


@pytest.mark.parametrize("nanosec", BAD_NANOSEC)
def test_the_decoders_reject_nanosec_outside_0_1e9(nanosec):
    """Typed messages (filter and head-pose nodes) and CDR bytes (the evaluator, the raw paths)."""
    msg = cloud(0, T0_S, nanosec)
    for decoded in (msg, parse_pointcloud2(serialize_message(msg))):
        with pytest.raises(MalformedCloudError, match=f"nanosec = {nanosec} is outside"):
            cloud_stamp_ns(decoded)


def _landmark_typed(tracker, msg):
    return filter_measurement(tracker, msg, N)[0]


def _landmark_cdr(tracker, msg):
    return track_cloud(tracker, parse_pointcloud2(serialize_message(msg)), N).outcome


@pytest.mark.parametrize("nanosec", BAD_NANOSEC)
@pytest.mark.parametrize("path", [_landmark_typed, _landmark_cdr], ids=["typed", "cdr"])
def test_landmark_step_rejects_the_stamp_and_takes_the_next_frame(path, nanosec):
    tracker = LandmarkTracker(make_filter("ukf", FilterConfig(), N))
    assert path(tracker, cloud(0, T0_S, 0)).status == INITIALIZED
    before = tracker.filter.x.copy()
    with pytest.raises(MalformedCloudError, match="nanosec"):
        path(tracker, cloud(1, T0_S, nanosec))
    np.testing.assert_array_equal(tracker.filter.x, before)
    assert tracker.last_stamp_ns == T0_S * 10**9
    # The next valid frame, 33 ms later, is an update, not dropped as stale.
    assert path(tracker, cloud(2, T0_S, 33_333_333)).status == UPDATED


@pytest.mark.parametrize("nanosec", BAD_NANOSEC)
def test_head_pose_step_rejects_the_stamp_and_takes_the_next_frame(nanosec):
    model_m = synthetic_face_model(1) / 1000.0
    face = model_m @ matrix_from_quat(exp_quat(np.array([0.1, -0.2, 0.3]))).T + [0, 0, 0.6]
    step = HeadPoseStep(head_pose_settings({"n_landmarks": model_m.shape[0]}), model_m)
    assert step.process(cloud(0, T0_S, 0, face)).outcome.status == INITIALIZED
    with pytest.raises(MalformedCloudError, match="nanosec"):
        step.process(cloud(1, T0_S, nanosec, face))
    assert step.tracker.last_stamp_ns == T0_S * 10**9
    assert step.process(cloud(2, T0_S, 33_333_333, face)).outcome.status == UPDATED


class _RecordingTracker:
    """Stands in for the tracker: records the stamps it is given."""

    def __init__(self) -> None:
        self.stamps: list[int] = []

    def process(self, z, stamp_ns):
        self.stamps.append(stamp_ns)
        raise _Reached


class _Reached(Exception):
    pass


@pytest.mark.parametrize("nanosec", [*GOOD_NANOSEC, *BAD_NANOSEC])
def test_head_pose_hri_input_checks_the_stamp_before_the_tracker(nanosec):
    msg = FacialLandmarks(width=640, height=480)
    msg.landmarks = [NormalizedPointOfInterest2D(x=0.5, y=0.5, c=1.0) for _ in range(70)]
    msg.header.stamp.sec, msg.header.stamp.nanosec = T0_S, nanosec
    tracker = _RecordingTracker()
    settings = head_pose_settings({"model": "rigid_head_2d", "n_landmarks": 70})
    step = HeadPoseStep(settings, None, None, "face_0", tracker=tracker)
    if nanosec < 10**9:
        with pytest.raises(_Reached):
            step.process_hri(msg)
        assert tracker.stamps == [T0_S * 10**9 + nanosec]
    else:
        with pytest.raises(MalformedCloudError, match="nanosec"):
            step.process_hri(msg)
        assert tracker.stamps == []
