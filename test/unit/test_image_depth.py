"""core.filters.image_depth: landmarks in image coordinates and one fused depth, noise from the
stream."""

from __future__ import annotations

import numpy as np
import pytest

from face_filter.core.filters.image_depth import (
    ConstantVelocityChannels,
    ImageDepthConfig,
    ImageDepthFilter,
    StreamNoise,
)
from face_filter.core.tracker import LandmarkTracker
from face_filter.pipeline.landmarks import landmark_settings, make_landmark_tracker
from face_filter.pipeline.profiles import apply_profile

N, T, DT = 54, 300, 1 / 30


def face_sequence(seed: int = 3):
    """A rigid 54-point face 0.6 m away drifting sideways and slowly in depth (the truth), and
    its measurement as a monocular detector gives it: 1 mm lateral noise per point and a depth
    noise of 6 mm common to every point (a size prior's), with the lateral positions scaled by
    the noisy depth as a back-projection does."""
    rng = np.random.default_rng(seed)
    shape = rng.normal(0.0, 0.04, (N, 3)) * [1.0, 1.0, 0.3]
    t = np.arange(T) * DT
    centre = np.stack([0.05 * np.sin(t), 0.02 * t, 0.6 + 0.03 * np.sin(0.5 * t)], axis=-1)
    truth = centre[:, None, :] + shape[None]
    depth_error = rng.normal(0.0, 0.006, (T, 1))
    ratio = (truth[..., 2] + depth_error) / truth[..., 2]
    measured = truth * ratio[..., None] + rng.normal(0.0, 0.001, (T, N, 3)) * [1, 1, 0]
    return truth, measured


def run(landmark_filter, measured):
    tracker = LandmarkTracker(landmark_filter)
    out = np.empty_like(measured)
    for k, z in enumerate(measured):
        tracker.process(z, int(round(k * DT * 1e9)))
        out[k] = landmark_filter.positions
    return out


def test_the_depth_common_noise_is_removed_and_the_error_falls():
    truth, measured = face_sequence()
    est = run(ImageDepthFilter(ImageDepthConfig(), N), measured)
    settle = slice(60, None)  # after the noise and size estimates have settled (2 s)
    raw_z = np.sqrt(np.mean((measured[settle, :, 2] - truth[settle, :, 2]) ** 2))
    est_z = np.sqrt(np.mean((est[settle, :, 2] - truth[settle, :, 2]) ** 2))
    raw_xy = np.sqrt(np.mean((measured[settle, :, :2] - truth[settle, :, :2]) ** 2))
    est_xy = np.sqrt(np.mean((est[settle, :, :2] - truth[settle, :, :2]) ** 2))
    # the depth is fused from 54 points' spread: well below the 6 mm common error
    assert est_z < 0.5 * raw_z
    assert est_xy < 0.8 * raw_xy


def test_stream_noise_recovers_a_white_noise_variance():
    rng = np.random.default_rng(7)
    sigma = 2.0e-3
    noise = StreamNoise(1.0, time_constant_s=1e6)  # plain average over the frames
    for _ in range(400):
        noise.add(0.3 + rng.normal(0.0, sigma, 108), DT)
    # the per-frame median of 108 |Δ²| has a relative std ~ 1.25/sqrt(108) = 0.12 in sigma,
    # i.e. 0.24 in sigma^2; averaged over 398 frames: 0.012; 5 of those
    assert noise.var == pytest.approx(sigma**2, rel=0.06)


def test_constant_velocity_channels_track_a_ramp_without_bias():
    ch = ConstantVelocityChannels(3)
    ch.start(np.ones(3, bool), np.zeros(3), 1e-6, 1.0)
    for k in range(1, 200):
        ch.predict(DT, 1e-4)
        ch.update(np.full(3, 0.5 * k * DT), 1e-6, np.ones(3, bool))
    np.testing.assert_allclose(ch.v, 0.5, rtol=1e-3)
    assert np.all(ch.P00 > 0) and np.all(ch.P00 * ch.P11 - ch.P01**2 > 0)


def test_the_real_faces_profile_builds_it_for_every_kalman_type_and_one_euro_ignores_it():
    from face_filter.pipeline.landmarks import landmark_params

    for kind in ("ekf", "ukf", "hybrid"):
        values = apply_profile({"filter_type": kind}, "real_faces", "landmarks", landmark_params())
        tracker = make_landmark_tracker(landmark_settings(values))
        assert isinstance(tracker.filter, ImageDepthFilter) and tracker.filter.kind == kind
    values = apply_profile(
        {"filter_type": "one_euro"}, "real_faces", "landmarks", landmark_params()
    )
    assert type(make_landmark_tracker(landmark_settings(values)).filter).__name__ == (
        "OneEuroLandmarks"
    )
    with pytest.raises(ValueError, match="'coordinates' = 'image_depth'"):
        landmark_settings({"coordinates": "image_depth", "robust.huber_k": 1.5})


def test_occluded_frames_are_predicted_through():
    truth, measured = face_sequence()
    measured[100:105] = np.nan
    est = run(ImageDepthFilter(ImageDepthConfig(), N), measured)
    assert np.isfinite(est).all()
    assert np.sqrt(np.mean((est[106:] - truth[106:]) ** 2)) < 0.01


def test_the_stated_variances_match_the_innovations_even_for_correlated_noise():
    """Noise correlated over frames (AR(1), ρ 0.7, as a detector's is) fools the white-noise
    estimate from second differences; the NIS calibration brings the mean NIS per degree of
    freedom to ~1 (the issue's band [0.7, 1.4]) while the estimate itself is unchanged."""
    truth, _ = face_sequence()
    rng = np.random.default_rng(11)
    noise = np.zeros_like(truth)
    for k in range(1, T):
        noise[k] = 0.7 * noise[k - 1] + rng.normal(0.0, 0.001, (N, 3))
    measured = truth + noise
    landmark_filter = ImageDepthFilter(ImageDepthConfig(), N)
    tracker = LandmarkTracker(landmark_filter)
    nis = []
    for k, z in enumerate(measured):
        outcome = tracker.process(z, int(round(k * DT * 1e9)))
        if k >= T // 2:
            nis.append(outcome.nis)
    per_dof = np.nanmean(nis) / 3
    assert 0.7 <= per_dof <= 1.4
    # the white-noise model's variances were off by more than 20 %: the calibration is at work
    assert abs(np.log(landmark_filter.scale_ab)) > 0.2


def test_fixed_lag_answers_keep_the_stamp_of_the_measurement_they_answer():
    from face_filter.io.pointcloud import landmarks_to_cloud
    from face_filter.io.pointcloud_cdr import parse_pointcloud2
    from face_filter.pipeline.landmarks import LandmarkStep

    truth, measured = face_sequence()
    values = {"coordinates": "image_depth", "fixed_lag_frames": 2}
    step = LandmarkStep.build(landmark_settings(values, "ukf"))
    causal = LandmarkStep.build(landmark_settings({"coordinates": "image_depth"}, "ukf"))
    stamps, answered, errors = [], [], {"lag": [], "causal": []}
    for k, z in enumerate(measured[:120]):
        stamp_ns = 1_000_000_000 + k * 33_333_333
        msg = landmarks_to_cloud(z, stamp_ns, "camera_optical_frame")
        stamps.append(stamp_ns)
        out, now = step.process(msg), causal.process(msg)
        if out.estimate is None:
            assert k < 2  # the first two measurements wait for their two later frames
            continue
        cloud = parse_pointcloud2(out.estimate)
        answered.append(cloud.header.stamp.sec * 1_000_000_000 + cloud.header.stamp.nanosec)
        if k >= 60:
            est = np.frombuffer(cloud.data, "<f4").reshape(-1, 6)[:, :3]
            errors["lag"].append(np.mean((est - truth[k - 2]) ** 2))
            est = np.frombuffer(parse_pointcloud2(now.estimate).data, "<f4").reshape(-1, 6)
            errors["causal"].append(np.mean((est[:, :3] - truth[k]) ** 2))
    assert answered == stamps[:-2]  # published 2 frames later, with the answered stamp
    assert np.mean(errors["lag"]) < np.mean(errors["causal"])  # the future frames help
    with pytest.raises(ValueError, match="'fixed_lag_frames' = 1"):
        landmark_settings({"fixed_lag_frames": 1}, "ukf")  # cartesian: no fixed lag
