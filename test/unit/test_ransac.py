"""core.robust.ransac: the landmarks that no rigid head motion explains are found, in 3D and in
pixels."""

import numpy as np
import pytest

from face_filter.core.geometry.rotations import exp_rotvec, geodesic_distance_deg
from face_filter.core.pose.models import camera_landmarks_m, project
from face_filter.core.robust.ransac import RansacGate, rigid_ransac_2d, rigid_ransac_3d
from face_filter.data.face_model import mean_face_model

FOCAL_PX = np.array([800.0, 800.0])
CENTRE_PX = np.array([320.0, 240.0])
ROTATION = exp_rotvec(np.array([0.1, -0.4, 0.05]))
POSITION_M = np.array([0.02, -0.01, 0.6])


def face_model_m() -> np.ndarray:
    return mean_face_model() / 1000.0


def corrupted(truth: np.ndarray, noise: float, outliers: np.ndarray, jump: float, seed: int):
    rng = np.random.default_rng(seed)
    z = truth + rng.normal(scale=noise, size=truth.shape)
    direction = rng.normal(size=(outliers.size, truth.shape[1]))
    z[outliers] += jump * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    return z


@pytest.mark.parametrize("fraction", [0.0, 0.2, 0.4])
def test_3d_outliers_are_exactly_the_displaced_landmarks(fraction):
    model = face_model_m()
    truth = camera_landmarks_m(ROTATION, POSITION_M, model)
    displaced = np.random.default_rng(5).permutation(54)[: int(fraction * 54)]
    z = corrupted(truth, 0.001, displaced, 0.03, seed=6)
    result = rigid_ransac_3d(model, z, threshold_m=0.005, rng=np.random.default_rng(7))
    assert sorted(np.flatnonzero(result.outliers)) == sorted(displaced)
    assert geodesic_distance_deg(result.rotation, ROTATION) < 0.5
    assert np.linalg.norm(result.position_m - POSITION_M) < 0.002


@pytest.mark.parametrize("fraction", [0.0, 0.2, 0.4])
def test_2d_outliers_are_exactly_the_displaced_landmarks(fraction):
    model = face_model_m()
    truth = project(camera_landmarks_m(ROTATION, POSITION_M, model), FOCAL_PX, CENTRE_PX)
    displaced = np.random.default_rng(8).permutation(54)[: int(fraction * 54)]
    z = corrupted(truth, 1.0, displaced, 40.0, seed=9)
    result = rigid_ransac_2d(model, z, FOCAL_PX, CENTRE_PX, 5.0, np.random.default_rng(10))
    assert sorted(np.flatnonzero(result.outliers)) == sorted(displaced)
    assert geodesic_distance_deg(result.rotation, ROTATION) < 2.0


def test_occluded_landmarks_are_neither_inliers_nor_outliers():
    model = face_model_m()
    z = camera_landmarks_m(ROTATION, POSITION_M, model)
    z[[0, 10, 20]] = np.nan
    z[30] += 0.05
    result = rigid_ransac_3d(model, z, 0.005, np.random.default_rng(0))
    assert np.flatnonzero(result.outliers).tolist() == [30]
    assert not result.inliers[[0, 10, 20]].any() and np.isnan(result.residuals[[0, 10, 20]]).all()


def test_too_few_visible_landmarks_reject_nothing():
    model = face_model_m()
    z = np.full((54, 3), np.nan)
    z[:3] = camera_landmarks_m(ROTATION, POSITION_M, model)[:3] + [0.0, 0.0, 0.1]
    result = rigid_ransac_3d(model, z, 0.005, np.random.default_rng(0))
    assert result.inliers[:3].all() and not result.outliers.any()


def test_the_same_seed_gives_the_same_answer():
    model = face_model_m()
    truth = camera_landmarks_m(ROTATION, POSITION_M, model)
    z = corrupted(truth, 0.002, np.arange(0, 54, 4), 0.02, seed=1)
    first = rigid_ransac_3d(model, z, 0.006, np.random.default_rng(3), hypotheses=16)
    again = rigid_ransac_3d(model, z, 0.006, np.random.default_rng(3), hypotheses=16)
    np.testing.assert_array_equal(first.residuals, again.residuals)


@pytest.mark.parametrize(
    "shapes, threshold, words",
    [(((54, 3), (53, 3)), 0.005, "one face"), (((54, 3), (54, 3)), 0.0, "threshold")],
)
def test_bad_arguments_are_refused_with_a_reason(shapes, threshold, words):
    with pytest.raises(ValueError, match=words):
        rigid_ransac_3d(
            np.zeros(shapes[0]), np.zeros(shapes[1]), threshold, np.random.default_rng()
        )


def _moving_face(frames: int, seed: int):
    """A rigid face sliding 3 mm per frame along x, 1 mm noise: truth and z (frames, 54, 3)."""
    model = face_model_m()
    truth = np.stack(
        [
            camera_landmarks_m(ROTATION, POSITION_M + [0.003 * k, 0.0, 0.0], model)
            for k in range(frames)
        ]
    )
    z = truth + np.random.default_rng(seed).normal(scale=0.001, size=truth.shape)
    return truth, z


def _track(filt, z, flags=None):
    from face_filter.core.tracker import LandmarkTracker, frame_stamps_ns

    tracker, out = LandmarkTracker(filt), []
    for k, stamp in enumerate(frame_stamps_ns(len(z), 30.0)):
        tracker.process(z[k][None], stamp)
        out.append(filt.positions[0].copy())
        if flags is not None and k:
            flags.update((k, int(j)) for j in np.flatnonzero(filt.last_gated[0]))
    return np.array(out)


def _ekf():
    from face_filter.core.filters import make_filter
    from face_filter.core.filters.models import FilterConfig

    return make_filter("ekf", FilterConfig(model="constant_velocity"), 54, "fast", (1,))


def test_ransac_gate_on_clean_data_is_the_inner_filter():
    _, z = _moving_face(30, seed=2)
    gate = RansacGate(_ekf())
    np.testing.assert_array_equal(_track(gate, z), _track(_ekf(), z))
    assert gate.gated_total == 0 and gate.restarted_total == 0


def test_ransac_gate_masks_a_spike_and_restarts_a_jumped_landmark():
    truth, z = _moving_face(30, seed=4)
    z[10, 5] += [0.02, 0.0, 0.0]  # one 20 mm spike
    z[15:, 40] += [0.0, 0.02, 0.0]  # a landmark that really moved by 20 mm from frame 15
    gate, flags = RansacGate(_ekf()), set()
    gated, plain = _track(gate, z, flags), _track(_ekf(), z)
    spike_error = (
        np.linalg.norm(gated[10, 5] - truth[10, 5]),
        np.linalg.norm(plain[10, 5] - truth[10, 5]),
    )
    assert spike_error[0] < 0.003 < 0.008 < spike_error[1]
    # landmark 40 is masked in frames 15-17, then restarts from its measurement
    assert {(10, 5), (15, 40), (16, 40), (17, 40)} <= flags
    assert gate.restarted_total == 1
    assert np.linalg.norm(gated[-1, 40] - z[-1, 40]) < 0.004
    # clean landmarks: one false alarm in 54 × 29 updates (landmark 37 at frame 23, a 4.6 mm
    # noise draw on a 5.8 mm prediction error of this σ_a = 1 m/s² model)
    assert flags - {(10, 5), (15, 40), (16, 40), (17, 40)} == {(23, 37)}


def test_ransac_gate_does_not_mask_a_landmark_returning_from_occlusion():
    truth, z = _moving_face(30, seed=5)
    z[10:20, 7] = np.nan  # hidden for 10 frames ...
    z[20:, 7] += [0.0, 0.0, 0.02]  # ... and back 20 mm away from its extrapolated track
    gate, flags = RansacGate(_ekf()), set()
    gated = _track(gate, z, flags)
    assert (20, 7) not in flags  # the first frame back is updated, not masked
    before, after = gated[19, 7], gated[20, 7]
    assert np.linalg.norm(after - z[20, 7]) < np.linalg.norm(before - z[20, 7]) - 0.005


def _pose_run(model_name: str, gate_threshold: float | None, seed: int = 11):
    """A head at rest, 40 frames of clean-noise landmarks, a few landmarks displaced by a
    mislabel (30 mm / 40 px) from frame 10: per-frame rotation error (deg) of the pose EKF, and
    the filter."""
    from face_filter.core.pose.filters import make_pose_filter
    from face_filter.core.pose.models import PoseFilterConfig
    from face_filter.core.robust.ransac import RansacPoseGate
    from face_filter.data.synthetic import CAMERA

    model = face_model_m()
    points = camera_landmarks_m(ROTATION, POSITION_M, model)
    two_d = model_name == "rigid_head_2d"
    truth = project(points, CAMERA.focal_length, CAMERA.principal_point) if two_d else points
    noise, jump = (1.0, 40.0) if two_d else (0.001, 0.03)
    displaced = np.array([3, 17, 30, 44, 50])
    rng = np.random.default_rng(seed)
    filt = make_pose_filter("ekf", PoseFilterConfig(model=model_name), model, CAMERA)
    if gate_threshold is not None:
        filt = RansacPoseGate(filt, gate_threshold, seed=seed)
    errors = []
    for k in range(40):
        z = truth + rng.normal(scale=noise, size=truth.shape)
        if k >= 10:
            z[displaced] += jump * np.array([1.0, 0.0, 0.0][: z.shape[1]])
        if k == 0:
            filt.initialize(z)
        else:
            filt.predict(1 / 30)
            filt.update(z)
        errors.append(geodesic_distance_deg(filt.rotation, ROTATION))
    return np.array(errors), filt, displaced


@pytest.mark.parametrize(
    "model_name, threshold", [("rigid_head_3d", 0.008), ("rigid_head_2d", 8.0)]
)
def test_ransac_pose_gate_leaves_out_the_mislabelled_landmarks(model_name, threshold):
    plain, _, _ = _pose_run(model_name, None)
    gated, gate, displaced = _pose_run(model_name, threshold)
    assert sorted(np.flatnonzero(gate.last_gated)) == sorted(displaced)
    assert gate.gated_total == 30 * displaced.size  # every corrupted update, no clean one
    # the mislabel biases the plain filter's rotation; the gated one stays at the clean level
    assert np.median(gated[20:]) < 0.5 * np.median(plain[20:])
    np.testing.assert_allclose(gated[:10], plain[:10], atol=1e-12)  # same until the mislabel


def test_ransac_pose_gate_reads_and_writes_through_to_the_filter():
    _, gate, _ = _pose_run("rigid_head_3d", 0.008)
    inner = gate.inner
    assert gate.P is inner.P and gate.config is inner.config and gate.kind == inner.kind
    gate.camera = "new camera"
    assert inner.camera == "new camera" and "camera" not in vars(gate)
    with pytest.raises(ValueError, match="threshold must be > 0"):
        type(gate)(inner, 0.0)


def test_a_coplanar_minimal_set_does_not_stop_the_batch_of_hypotheses():
    """Four coplanar landmarks leave the weak-perspective start's normal equations singular
    (numpy raised LinAlgError for the whole batch of hypotheses); the batch now gets the
    least-norm start for it and the regular sets' starts unchanged."""
    from face_filter.core.pose.baselines import weak_perspective_pose

    model = face_model_m()
    model[:4, 2] = model[0, 2]  # points 0-3 at one depth: on a plane, exactly
    pixels = project(camera_landmarks_m(ROTATION, POSITION_M, model), FOCAL_PX, CENTRE_PX)
    regular, coplanar = np.full((2,) + pixels.shape, np.nan)
    regular[[10, 20, 30, 40]] = pixels[[10, 20, 30, 40]]
    coplanar[:4] = pixels[:4]
    R, T = weak_perspective_pose(model, np.stack([regular, coplanar]), FOCAL_PX, CENTRE_PX)
    R_alone, T_alone = weak_perspective_pose(model, regular, FOCAL_PX, CENTRE_PX)
    np.testing.assert_allclose(R[0], R_alone, atol=1e-12)
    np.testing.assert_allclose(T[0], T_alone, atol=1e-12)
    assert np.isfinite(R[1]).all() and np.isfinite(T[1]).all()
