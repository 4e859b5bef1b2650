"""head_pose_node in this process: estimated face model, malformed 2D messages, /tf, start-up
errors, the camera from parameters, and the landmark nodes' refusal of the pose models. The
publisher → head_pose_node round trip runs in test/system/test_node_pose.py."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from pipeline_helpers import pose_from_message
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_env import spin_until
from sensor_msgs.msg import PointCloud2

from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.metrics import MM_PER_M
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.data.face_model import mean_face_model
from face_filter.data.sequence import open_database
from face_filter.io.pointcloud import (
    cloud_stamp_ns,
    landmarks_to_cloud,
)
from face_filter.nodes import faces as node_faces
from face_filter.nodes.common import StartupError, landmark_qos
from face_filter.nodes.filter_node import FilterNode
from face_filter.nodes.head_pose_node import HeadPoseNode

SEED = 4
INPUT = {"rigid_head_3d": "landmarks/measured", "rigid_head_2d": "landmarks/measured_2d"}


@pytest.fixture(scope="module")
def sequence():
    db = open_database()
    pose = db.pose(1, 1)
    return {
        "db": db,
        "camera": db.camera(),
        "model_m": db.face_model(1) / MM_PER_M,
        "rotation": rotation_matrices(pose[:, 3], pose[:, 4], pose[:, 5]),
        "position_m": pose[:, :3] / MM_PER_M,
    }


class Sender:
    """A FilterNode and a client that publishes clouds to it and keeps its head poses."""

    def __init__(self, context, **params) -> None:
        overrides = [Parameter("diagnostics_period_s", value=0.1)]
        overrides += [
            Parameter(name.replace("__", "."), value=value) for name, value in params.items()
        ]
        self.node = HeadPoseNode("head_pose_node", context=context, parameter_overrides=overrides)
        self.client = Node("pose_sender", context=context)
        qos = landmark_qos("reliable", 100)
        self.pub = self.client.create_publisher(PointCloud2, INPUT[self.node.params["model"]], qos)
        self.poses: list[PoseWithCovarianceStamped] = []
        self.filtered: list[PointCloud2] = []
        self.diagnostics: list[dict[str, str]] = []
        self.client.create_subscription(
            PoseWithCovarianceStamped, "head_pose", self.poses.append, qos
        )
        self.client.create_subscription(
            PointCloud2, "landmarks/filtered", self.filtered.append, qos
        )
        self.client.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: self.diagnostics.extend(
                {kv.key: kv.value for kv in s.values} for s in m.status
            ),
            10,
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        spin_until(
            self.executor,
            lambda: (
                self.pub.get_subscription_count() >= 1
                and self.node.estimate_pub.get_subscription_count() >= 1
            ),
            what="matching",
        )

    def wait_diagnostics(self, key: str, value: str) -> dict[str, str]:
        spin_until(
            self.executor,
            lambda: any(d.get(key) == value for d in self.diagnostics),
            what=f"{key} = {value}",
        )
        return next(d for d in self.diagnostics if d.get(key) == value)


def measured_frames(n: int, sigma_m: float = 0.001) -> list[tuple[int, np.ndarray]]:
    """(stamp_ns, z float32-exact) of the first n frames of user 1, video 1 with noise."""
    from face_filter.data.noise import gaussian_measurements
    from face_filter.data.sequence import ground_truth_m

    z = gaussian_measurements(ground_truth_m(open_database(), 1, 1)[:n], sigma_m, 0, 1, 1, [0])[0]
    return [
        (1_000_000_000 + k * 33_333_333, zk.astype(np.float32).astype(float))
        for k, zk in enumerate(z)
    ]


def test_estimated_face_model_publishes_nothing_for_k_minus_1_frames_then_tracks(ros_context):
    from face_filter.core.pose.baselines import estimate_face_model

    k_frames = 5
    h = Sender(
        ros_context,
        model="rigid_head_3d",
        face_model__source="estimated",
        face_model__estimation_frames=k_frames,
    )
    frames = measured_frames(12)
    for stamp_ns, z in frames:
        h.pub.publish(landmarks_to_cloud(z, stamp_ns, "camera_optical_frame"))
    answered = len(frames) - k_frames + 1
    spin_until(
        h.executor,
        lambda: len(h.poses) >= answered and len(h.filtered) >= answered,
        what="head poses and landmarks",
    )
    h.wait_diagnostics("received", str(len(frames)))
    assert [cloud_stamp_ns(m) for m in h.poses] == [s for s, _ in frames[k_frames - 1 :]]
    assert len(h.filtered) == len(frames) - k_frames + 1
    model_m = estimate_face_model(np.stack([z for _, z in frames[:k_frames]]))
    np.testing.assert_allclose(h.node.tracker.face_model_m, model_m, rtol=0, atol=1e-15)
    oracle = LandmarkTracker(make_pose_filter("ekf", PoseFilterConfig(), model_m))
    for (stamp_ns, z), msg in zip(frames[k_frames - 1 :], h.poses):
        oracle.process(z, stamp_ns)
        T, q, _ = pose_from_message(msg)
        np.testing.assert_allclose(T, oracle.filter.position_m, rtol=1e-12)
        np.testing.assert_allclose(q, oracle.filter.quat, rtol=0, atol=1e-12)
    diagnostics = h.wait_diagnostics("enrolling", str(k_frames - 1))
    assert diagnostics["initialized"] == "1"


def test_malformed_2d_messages_rejected_and_state_kept(ros_context, sequence):
    from face_filter.core.pose.models import project
    from face_filter.io.pointcloud import pixels_to_cloud

    h = Sender(ros_context, model="rigid_head_2d", filter_type="ukf")
    cam = sequence["camera"]
    frames = [
        (s, project(z, cam.focal_length, cam.principal_point).astype(np.float32).astype(float))
        for s, z in measured_frames(3)
    ]
    h.pub.publish(pixels_to_cloud(frames[0][1], frames[0][0], "camera_optical_frame"))
    h.pub.publish(
        landmarks_to_cloud(np.zeros((54, 3)), frames[1][0], "camera_optical_frame")
    )  # x, y, z: no u, v
    h.pub.publish(
        pixels_to_cloud(frames[1][1][:53], frames[1][0], "camera_optical_frame")
    )  # 53 points
    for stamp_ns, px in frames[1:]:
        h.pub.publish(pixels_to_cloud(px, stamp_ns, "camera_optical_frame"))
    spin_until(h.executor, lambda: len(h.poses) >= 3, what="3 head poses")
    diagnostics = h.wait_diagnostics("received", "5")
    assert diagnostics["rejected"] == "2" and diagnostics["updated"] == "2"
    oracle = LandmarkTracker(
        make_pose_filter("ukf", PoseFilterConfig(model="rigid_head_2d"), sequence["model_m"], cam)
    )
    for stamp_ns, px in frames:
        oracle.process(px, stamp_ns)
    np.testing.assert_allclose(
        pose_from_message(h.poses[-1])[0], oracle.filter.position_m, rtol=1e-12
    )


def test_tf_broadcast_when_tf2_ros_imports(ros_context, monkeypatch):
    sent = []

    class FakeBroadcaster:
        def __init__(self, node):
            self.node = node

        def sendTransform(self, transform):  # noqa: N802 (tf2_ros's name)
            sent.append(transform)

    monkeypatch.setattr(node_faces, "TransformBroadcaster", FakeBroadcaster)
    h = Sender(ros_context, model="rigid_head_3d", face_id="abc")
    for stamp_ns, z in measured_frames(3):
        h.pub.publish(landmarks_to_cloud(z, stamp_ns, "camera_optical_frame"))
    spin_until(h.executor, lambda: len(h.poses) >= 3, what="3 head poses")
    # The REP-155 pair per pose: face_<id> in the camera frame, gaze_<id> in face_<id>.
    assert [[t.child_frame_id for t in pair] for pair in sent] == [["face_abc", "gaze_abc"]] * 3
    face, gaze = sent[-1]
    assert (face.header.frame_id, gaze.header.frame_id) == ("camera_optical_frame", "face_abc")
    assert face.header.stamp == h.poses[-1].header.stamp


def test_without_tf2_ros_or_broadcast_tf_false_no_broadcaster(ros_context, monkeypatch):
    import importlib.util

    assert importlib.util.find_spec("tf2_ros") is None  # this venv: the guard's other branch
    assert node_faces.TransformBroadcaster is None
    # tf2_msgs (built into the venv) stands in: TFMessage on /tf with tf2_ros's QoS.
    assert isinstance(Sender(ros_context, model="rigid_head_3d").node.tf, node_faces.TfPublisher)
    monkeypatch.setattr(
        node_faces, "TransformBroadcaster", lambda node: pytest.fail("must not be built")
    )
    node = HeadPoseNode(
        "head_pose_node_no_tf",
        context=ros_context,
        parameter_overrides=[
            Parameter("model", value="rigid_head_3d"),
            Parameter("broadcast_tf", value=False),
        ],
    )
    assert node.tf is None


@pytest.mark.parametrize(
    "params, words",
    [
        (
            {"model": "rigid_head_2d", "face_model.source": "estimated"},
            ["estimated", "rigid_head_3d"],
        ),
        ({"model": "rigid_head_2d", "camera.fx": 500.0}, ["camera.fx", "or none"]),
        (
            {"model": "rigid_head_3d", "implementation": "reference", "filter_type": "ekf"},
            ["no filterpy reference"],
        ),
        (
            {"model": "rigid_head_3d", "face_model.path": "/nonexistent/model.txt"},
            ["face_model", "/nonexistent/model.txt"],
        ),
        ({"model": "rigid_head_3d", "n_landmarks": 53}, ["53"]),
        (
            {"face_id_source": "namespace", "faces_namespace": "humans/faces"},
            ["faces_namespace", "absolute"],
        ),
        (
            {"model": "rigid_head_3d", "filter_type": "hybrid"},
            ["'filter_type' = 'hybrid'", "'ekf', 'ukf'"],
        ),
    ],
)
def test_bad_pose_and_face_parameters_are_one_line_startup_errors(ros_context, params, words):
    with pytest.raises(StartupError) as error:
        HeadPoseNode(
            "head_pose_node",
            context=ros_context,
            parameter_overrides=[Parameter(name, value=value) for name, value in params.items()],
        )
    message = str(error.value)
    assert "\n" not in message and all(w in message for w in words), message


def test_camera_from_parameters_equals_the_mat_file(ros_context, sequence):
    cam = sequence["camera"]
    fx, fy = cam.focal_length
    cx, cy = cam.principal_point
    node = HeadPoseNode(
        "head_pose_node",
        context=ros_context,
        parameter_overrides=[
            Parameter("model", value="rigid_head_2d"),
            Parameter("camera.fx", value=float(fx)),
            Parameter("camera.fy", value=float(fy)),
            Parameter("camera.cx", value=float(cx)),
            Parameter("camera.cy", value=float(cy)),
        ],
    )
    np.testing.assert_array_equal(node.camera.focal_length, cam.focal_length)
    np.testing.assert_array_equal(node.camera.principal_point, cam.principal_point)


@pytest.mark.parametrize("model", ["rigid_head_3d", "rigid_head_2d"])
def test_a_landmark_node_refuses_the_pose_models_pointing_to_head_pose_node(ros_context, model):
    with pytest.raises(StartupError) as error:
        FilterNode(
            "ukf",
            "ukf_node",
            context=ros_context,
            parameter_overrides=[Parameter("model", value=model)],
        )
    message = str(error.value)
    assert "\n" not in message and "head_pose_node" in message and model in message


def test_head_pose_node_declares_no_landmark_filter_parameter(ros_context):
    node = HeadPoseNode(
        "head_pose_node",
        context=ros_context,
        parameter_overrides=[Parameter("gating.probability", value=0.997)],
    )
    assert not node.has_parameter("gating.probability")
    assert node.has_parameter("pose.ukf.alpha") and not node.has_parameter("one_euro.beta")
    node.destroy_node()


def test_an_absurd_finite_coordinate_is_rejected_and_counted(ros_context):
    h = Sender(ros_context, model="rigid_head_3d")
    frames = measured_frames(3)
    absurd = frames[1][1].copy()
    absurd[5, 0] = 3.0e38
    for k, (stamp_ns, z) in enumerate(frames):
        h.pub.publish(
            landmarks_to_cloud(absurd if k == 1 else z, stamp_ns, "camera_optical_frame")
        )
    diagnostics = h.wait_diagnostics("received", "3")
    assert diagnostics["rejected"] == "1" and diagnostics["updated"] == "1"
    spin_until(h.executor, lambda: len(h.poses) >= 2, what="two head poses")
    oracle = LandmarkTracker(make_pose_filter("ekf", PoseFilterConfig(), h.node.face_model_m))
    for stamp_ns, z in (frames[0], frames[2]):
        oracle.process(z, stamp_ns)
    np.testing.assert_allclose(
        pose_from_message(h.poses[-1])[0], oracle.filter.position_m, rtol=1e-12
    )
    assert "max_abs_coordinate_m" in h.node.last_rejection


def test_2d_camera_info_replaces_the_fallback_and_restarts_the_face(ros_context, sequence):
    """The camera's CameraInfo on /camera/camera_info (best effort, as drivers publish it) replaces
    the camera.* fallback: the face posed with the fallback starts again, then its depth is the
    truth's (the fallback's f is twice the camera's, which would double it)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo

    from face_filter.core.pose.models import project
    from face_filter.io.pointcloud import pixels_to_cloud

    h = Sender(ros_context, model="rigid_head_2d")
    assert h.node.intrinsics_source == "camera.* fallback"
    fallback = sequence["camera"]
    focal, centre = np.asarray(fallback.focal_length) / 2, np.array([320.0, 240.0])
    frames = [
        (s, project(z, focal, centre).astype(np.float32).astype(float))
        for s, z in measured_frames(12, sigma_m=1e-5)
    ]
    for stamp_ns, px in frames[:2]:
        h.pub.publish(pixels_to_cloud(px, stamp_ns, "camera_optical_frame"))
    spin_until(h.executor, lambda: len(h.poses) >= 1, what="a pose with the fallback")
    info_pub = h.client.create_publisher(
        CameraInfo,
        "/camera/camera_info",
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    spin_until(h.executor, lambda: info_pub.get_subscription_count() >= 1, what="camera_info")
    info = CameraInfo(width=640, height=480)
    info.k = [focal[0], 0.0, centre[0], 0.0, focal[1], centre[1], 0.0, 0.0, 1.0]
    info_pub.publish(info)
    spin_until(
        h.executor,
        lambda: h.node.intrinsics_source == "CameraInfo on /camera/camera_info",
        what="the camera's K",
    )
    assert not h.node.tracker.filter.initialized  # posed with other intrinsics: restarted
    count = len(h.poses)
    for stamp_ns, px in frames[2:]:
        h.pub.publish(pixels_to_cloud(px, stamp_ns, "camera_optical_frame"))
    spin_until(h.executor, lambda: len(h.poses) >= count + 9, what="poses with the camera's K")
    depth = h.poses[-1].pose.pose.position.z
    # 10 µm noise on 3D points about 0.5 m away: the 2D pose is exact to far below 1 %
    assert depth == pytest.approx(sequence["position_m"][11][2], rel=0.01)
    diagnostics = h.wait_diagnostics(
        "intrinsics",
        f"CameraInfo on /camera/camera_info: fx {focal[0]:.1f} fy {focal[1]:.1f} "
        "c (320.0, 240.0) px",
    )
    assert diagnostics["received"] == "12"


@pytest.mark.parametrize(
    "overrides, profile",
    [
        ({}, "paper"),
        ({"face_id_source": "namespace"}, "real_faces"),
        ({"profile": "real_faces"}, "real_faces"),
    ],
)
def test_head_pose_node_resolves_its_profile_from_the_input(
    ros_context, capfd, overrides, profile
):
    from face_filter.pipeline.profiles import PROFILES

    node = HeadPoseNode(
        "head_pose_node",
        context=ros_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    try:
        assert node.profile.name == profile
        for name, value in PROFILES[profile]["head_pose"].items():  # the camera helper's values
            assert node.params[name] == value
        # real faces: the layout's mean face; the paper's reproduction: synthetic user 1
        expected = mean_face_model() if profile == "real_faces" else open_database().face_model(1)
        np.testing.assert_array_equal(node.face_model_m, expected / MM_PER_M)
        said = (
            "the 54-point mean face (face_model.source mean)"
            if profile == "real_faces"
            else "user 1 of the embedded synthetic database (face_model.source dataset)"
        )
        assert f"face model: {said}" in capfd.readouterr().err
    finally:
        node.destroy_node()
