"""pipeline.head_pose: pose → PoseWithCovarianceStamped / TransformStamped layout, settings, and
the step head_pose_node and replay share."""

import numpy as np
import pytest
from example_counts import PROPERTY_EXAMPLES
from pipeline_helpers import pose_from_message
from std_msgs.msg import Header

from face_filter.core.geometry.rotations import exp_quat, matrix_from_quat
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.data.face_model import synthetic_face_model
from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.pipeline.head_pose import (
    HeadPoseStep,
    head_pose_settings,
    pose_transform,
    pose_with_covariance,
)
from face_filter.pipeline.parameters import SettingsError

# Hostile messages per filter, scaled with the property tests (example_counts).
HOSTILE_MESSAGES = 5 * PROPERTY_EXAMPLES


def filter_pose_measurement(tracker, msg, model, n_landmarks, child_frame_id):
    """One message through a HeadPoseStep around ``tracker``."""
    settings = head_pose_settings({"model": model, "n_landmarks": n_landmarks})
    return HeadPoseStep(settings, None, None, child_frame_id, tracker=tracker).process(msg)


@pytest.fixture
def initialised():
    model_m = synthetic_face_model(1) / 1000.0
    q = exp_quat(np.array([0.1, -0.2, 0.3]))
    z = model_m @ matrix_from_quat(q).T + [0.01, -0.02, 0.6]
    filt = make_pose_filter("ekf", PoseFilterConfig(), model_m)
    filt.initialize(z)
    return filt, q


def test_pose_message_is_xyzw_and_the_6x6_block_row_major(initialised):
    filt, q = initialised
    header = Header(frame_id="cam")
    header.stamp.sec = 5
    msg = pose_with_covariance(filt, header)
    assert (msg.header.frame_id, msg.header.stamp.sec) == ("cam", 5)
    o = msg.pose.pose.orientation
    np.testing.assert_allclose(
        [o.x, o.y, o.z, o.w], [*q[1:], q[0]], atol=1e-12
    )  # exact pose: Kabsch recovers it
    np.testing.assert_allclose(
        [msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z],
        [0.01, -0.02, 0.6],
        atol=1e-12,
    )
    cov = np.asarray(msg.pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(
        cov, filt.P[:6, :6]
    )  # x, y, z, rotX, rotY, rotZ = δT, δθ (camera axes)
    assert cov[0, 5] == filt.P[0, 5] and cov[5, 0] == filt.P[5, 0]
    T, q_back, cov_back = pose_from_message(msg)
    np.testing.assert_array_equal(q_back, filt.quat)
    np.testing.assert_array_equal(cov_back, cov)
    transform = pose_transform(filt, header, "face_9")
    assert transform.child_frame_id == "face_9" and transform.header.frame_id == "cam"
    r = transform.transform.rotation
    assert [r.x, r.y, r.z, r.w] == [o.x, o.y, o.z, o.w]
    assert transform.transform.translation.z == msg.pose.pose.position.z


def test_numerical_failure_resets_the_tracker_and_answers_nothing(initialised, monkeypatch):
    filt, _ = initialised
    tracker = LandmarkTracker(filt)
    cloud = landmarks_to_cloud(filt.positions, 10, "cam")
    assert filter_pose_measurement(tracker, cloud, "rigid_head_3d", 54, "face_0").pose is not None

    def broken(z):
        raise np.linalg.LinAlgError("Matrix is not positive definite")

    monkeypatch.setattr(filt, "update", broken)
    answer = filter_pose_measurement(
        tracker, landmarks_to_cloud(filt.positions, 20, "cam"), "rigid_head_3d", 54, "face_0"
    )
    assert (
        answer.outcome is None
        and answer.pose is None
        and "positive definite" in answer.numerical_failure
    )
    assert tracker.last_stamp_ns is None and not filt.initialized  # the next message initialises


def test_pose_settings_map_names():
    config = head_pose_settings(
        {
            "model": "rigid_head_2d",
            "pose.pixel_noise_std": 2.0,
            "pose.ukf.alpha": 0.5,
            "measurement_noise_std": 0.5,
        }
    ).config
    assert (config.model, config.pixel_noise_std, config.alpha) == ("rigid_head_2d", 2.0, 0.5)
    assert (
        config.measurement_noise_std == PoseFilterConfig().measurement_noise_std
    )  # a landmark-model name
    with pytest.raises(SettingsError, match="'pose.ukf.alpha' = 0.0"):
        head_pose_settings({"pose.ukf.alpha": 0.0})


def test_mean70_is_the_70_point_mean_face_and_needs_70_landmarks():
    from face_filter.data.face_model_70 import mean_face_model_70
    from face_filter.pipeline.head_pose import load_face_model

    settings = head_pose_settings({"face_model.source": "mean70", "n_landmarks": 70})
    np.testing.assert_array_equal(load_face_model(settings), mean_face_model_70() / 1000.0)
    with pytest.raises(SettingsError, match="'face_model.source' = 'mean70'.*got 54"):
        head_pose_settings({"face_model.source": "mean70"})


def test_mean_is_the_layouts_mean_face_and_the_line_names_it():
    from face_filter.data.face_model import mean_face_model
    from face_filter.data.face_model_70 import SHARED_WITH_54, mean_face_model_70
    from face_filter.pipeline.head_pose import face_model_line, load_face_model

    upna = head_pose_settings({"face_model.source": "mean", "model": "rigid_head_2d"})
    model_54 = load_face_model(upna)
    np.testing.assert_array_equal(model_54, mean_face_model() / 1000.0)
    ros = head_pose_settings({"face_model.source": "mean", "n_landmarks": 70})
    model_70 = load_face_model(ros)
    np.testing.assert_array_equal(model_70, mean_face_model_70() / 1000.0)
    # one face: the two agree exactly on their 26 shared anatomical points
    i70, i54 = zip(*SHARED_WITH_54.items())
    np.testing.assert_array_equal(model_70[list(i70)], model_54[list(i54)])
    assert face_model_line(upna) == "face model: the 54-point mean face (face_model.source mean)"
    assert face_model_line(head_pose_settings({})) == (
        "face model: user 1 of the embedded synthetic database (face_model.source dataset)"
    )
    with pytest.raises(SettingsError, match="'face_model.source' = 'mean'.*n_landmarks is 68"):
        head_pose_settings({"face_model.source": "mean", "n_landmarks": 68})
    with pytest.raises(SettingsError, match="'face_model.path' = 'm.txt'.*'dataset'"):
        head_pose_settings({"face_model.source": "mean", "face_model.path": "m.txt"})


def test_ransac_enabled_gates_the_pose_filter_and_counts_in_the_diagnostics():
    from face_filter.core.robust.ransac import RansacPoseGate

    model_m = synthetic_face_model(1) / 1000.0
    q = exp_quat(np.array([0.1, -0.2, 0.3]))
    truth = model_m @ matrix_from_quat(q).T + [0.01, -0.02, 0.6]
    settings = head_pose_settings({"pose.ransac.enabled": True, "pose.ransac.threshold_m": 0.005})
    assert settings.ransac.threshold("rigid_head_3d") == 0.005
    step = HeadPoseStep(settings, model_m)
    assert step.counters() == {"ransac_gated_landmarks": "0"}
    for k in range(5):
        z = truth.copy()
        z[[7, 8]] += [0.03, 0.0, 0.0]  # two mislabelled points, 30 mm off
        step.process(landmarks_to_cloud(z, 1_000_000_000 + k * 33_333_333, "camera"))
    assert isinstance(step.tracker.filter, RansacPoseGate)
    assert step.counters() == {"ransac_gated_landmarks": "10"}  # 2 points × 5 frames
    assert HeadPoseStep(head_pose_settings({}), model_m).counters() == {}


def test_a_diverged_state_resets_instead_of_raising_on_encode(initialised, monkeypatch):
    import dataclasses

    filt, _ = initialised
    tracker = LandmarkTracker(filt)
    assert (
        filter_pose_measurement(
            tracker, landmarks_to_cloud(filt.positions, 10, "cam"), "rigid_head_3d", 54, "face_0"
        ).pose
        is not None
    )

    def diverging(z):
        filt.state = dataclasses.replace(
            filt.state, position_m=np.array([0.0, 0.0, 1e39])
        )  # beyond float32
        return np.array(1.0)

    monkeypatch.setattr(filt, "update", diverging)
    answer = filter_pose_measurement(
        tracker, landmarks_to_cloud(np.zeros((54, 3)), 20, "cam"), "rigid_head_3d", 54, "face_0"
    )
    assert (
        answer.outcome is None
        and answer.landmarks is None
        and "diverged" in answer.numerical_failure
    )
    assert not filt.initialized


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("model", ["rigid_head_3d", "rigid_head_2d"])
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_hostile_values_never_raise_anything_but_malformed(model, kind):
    """Scaled (0, 1e-30 ... 3e37), collapsed, random, partly or wholly NaN frames and stamp jumps:
    every message is answered, reset or rejected; none raises. Seed 6 drives a filter past float32
    (landmarks of 1e39 m), which raised in the encoder before the divergence reset."""
    from rclpy.serialization import serialize_message

    from face_filter.core.pose.models import project
    from face_filter.data.sequence import ground_truth_m, open_database
    from face_filter.io.pointcloud import MalformedCloudError, pixels_to_cloud
    from face_filter.io.pointcloud_cdr import parse_pointcloud2

    db = open_database()
    camera = db.camera()
    truth = ground_truth_m(db, 1, 1)
    base = (
        truth
        if model == "rigid_head_3d"
        else project(truth, camera.focal_length, camera.principal_point)
    )
    encode = landmarks_to_cloud if model == "rigid_head_3d" else pixels_to_cloud
    settings = head_pose_settings({"model": model, "filter_type": kind})
    step = HeadPoseStep(settings, db.face_model(1) / 1000.0, camera, "face_0")
    rng = np.random.default_rng(6)
    answered = failures = 0
    for k in range(HOSTILE_MESSAGES):
        z = base[k % len(base)].copy()
        r = rng.random()
        if r < 0.15:
            z = z * rng.choice([1e-30, 1e-6, 0.0, -1.0, 1e6, 3e37])
        elif r < 0.3:
            z[rng.random(54) < rng.random()] = np.nan
        elif r < 0.4:
            z[:] = z[0]
        elif r < 0.5:
            z = rng.normal(scale=rng.choice([1e-3, 1.0, 1e4]), size=z.shape)
        elif r < 0.55:
            z[:] = np.nan
        stamp_ns = (
            10**9 + k * 33_333_333 + (int(rng.integers(-2e9, 2e9)) if rng.random() < 0.05 else 0)
        )
        try:
            cdr = serialize_message(
                encode(z.astype(np.float32).astype(float), max(stamp_ns, 0), "cam")
            )
        except ValueError:  # ±Inf after the float32 cast: not a message anyone can send
            continue
        try:
            answer = step.process(parse_pointcloud2(cdr))
        except MalformedCloudError:
            continue
        answered += answer.landmarks is not None
        failures += bool(answer.numerical_failure)
    assert answered > 2 * HOSTILE_MESSAGES // 3
    print(f"{model} {kind}: {answered} answered, {failures} numerical resets")
