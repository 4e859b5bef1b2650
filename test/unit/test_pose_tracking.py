"""core.pose.tracking.EnrollingPoseTracker: K frames collected, a model estimated, then tracked."""

import numpy as np
import pytest

from face_filter.core.pose.baselines import estimate_face_model
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig
from face_filter.core.pose.tracking import EnrollingPoseTracker
from face_filter.core.tracker import (
    DROPPED_STALE,
    ENROLLING,
    INITIALIZED,
    UPDATED,
    LandmarkTracker,
)
from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m, open_database

FRAME_NS = 33_333_333


@pytest.fixture(scope="module")
def frames():
    return gaussian_measurements(ground_truth_m(open_database(), 1, 1)[:12], 0.001, 0, 1, 1, [0])[
        0
    ]


def build(model_m):
    return LandmarkTracker(make_pose_filter("ekf", PoseFilterConfig(), model_m))


def test_k_frames_then_the_model_of_those_frames_and_the_kth_initialises(frames):
    tracker = EnrollingPoseTracker(build, 4)
    statuses = [tracker.process(z, k * FRAME_NS).status for k, z in enumerate(frames[:6])]
    assert statuses == [ENROLLING] * 3 + [INITIALIZED, UPDATED, UPDATED]
    np.testing.assert_array_equal(tracker.face_model_m, estimate_face_model(frames[:4]))
    oracle = build(estimate_face_model(frames[:4]))
    for k in range(3, 6):
        oracle.process(frames[k], k * FRAME_NS)
    np.testing.assert_array_equal(tracker.filter.positions, oracle.filter.positions)
    counts = tracker.counts
    assert (counts.enrolling, counts.initialized, counts.updated) == (3, 1, 2)
    tracker.reset()  # keeps the model, forgets the state
    assert tracker.process(frames[6], 6 * FRAME_NS).status == INITIALIZED
    np.testing.assert_array_equal(tracker.face_model_m, estimate_face_model(frames[:4]))


def test_a_landmark_unseen_in_k_frames_delays_the_model_and_stale_stamps_are_dropped(frames):
    z = frames.copy()
    z[:3, 10] = np.nan  # landmark 10 first seen in frame 3
    tracker = EnrollingPoseTracker(build, 3)
    assert tracker.process(z[0], 0).status == ENROLLING
    assert tracker.process(z[1], 0).status == DROPPED_STALE
    statuses = [tracker.process(z[k], k * FRAME_NS).status for k in range(1, 5)]
    assert statuses == [
        ENROLLING,
        ENROLLING,
        INITIALIZED,
        UPDATED,
    ]  # frames 1-3 hold landmark 10 once
    np.testing.assert_array_equal(tracker.face_model_m, estimate_face_model(z[1:4]))
    assert np.all(np.isfinite(tracker.face_model_m))
    assert tracker.counts.dropped_stale == 1
    with pytest.raises(ValueError, match="at least 2 frames"):
        EnrollingPoseTracker(build, 1)
