"""filter_node with several faces: three faces appear, overlap and vanish.

Each face's output must equal a single-face run (the offline tracker) on that face's messages
alone, and a face silent for face_timeout_s must be dropped (tracker and publishers; /diagnostics
counts it).
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from pipeline_helpers import pose_from_message
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_env import spin_until
from sensor_msgs.msg import PointCloud2

from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.io.pointcloud import cloud_stamp_ns, cloud_to_points, landmarks_to_cloud
from face_filter.nodes.common import landmark_qos
from face_filter.nodes.filter_node import FilterNode
from face_filter.nodes.head_pose_node import HeadPoseNode

N = 54
T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
TIMEOUT_S = (
    1.5  # well above a loaded machine's stalls (0.5 s let a face time out mid-schedule at load 7)
)
# Face -> the steps at which it sends a frame: a and b overlap, b and c overlap, a vanishes first.
SCHEDULE = {"a": range(0, 20), "b": range(10, 30), "c": range(20, 40)}
QOS = landmark_qos("reliable", 100)


def face_frames(face: str, steps: range) -> list[tuple[int, np.ndarray]]:
    """(stamp_ns, z (N, 3) m float32-exact) of one face: its own smooth motion and noise."""
    seed = ord(face)
    base = np.random.default_rng(seed).normal(scale=0.05, size=(N, 3)) + [
        0.1 * (seed - 98),
        0.0,
        0.6,
    ]
    rng = np.random.default_rng(seed + 1)
    return [
        (
            T0_NS + k * FRAME_NS,
            (base + 0.001 * k + rng.normal(scale=0.001, size=(N, 3)))
            .astype(np.float32)
            .astype(float),
        )
        for k in steps
    ]


class Client:
    def __init__(self, context, node: FilterNode) -> None:
        self.node = node
        self.client = Node("faces_test_client", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self.executor.add_node(self.client)
        self.outputs: dict[str, dict[int, object]] = {}
        self.diagnostics: list[dict[str, str]] = []
        self.client.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: self.diagnostics.extend(
                {kv.key: kv.value for kv in s.values} for s in m.status
            ),
            10,
        )

    def listen(self, face: str, topic: str, msg_type, decode) -> None:
        store = self.outputs.setdefault(face, {})
        self.client.create_subscription(
            msg_type, topic, lambda m: store.__setitem__(cloud_stamp_ns(m), decode(m)), QOS
        )

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_diagnostics(self, key: str, value: str, timeout_s: float = 10.0) -> dict[str, str]:
        spin_until(
            self.executor,
            lambda: any(d.get(key) == value for d in self.diagnostics),
            timeout_s,
            what=f"diagnostics {key} = {value}",
        )
        return next(d for d in self.diagnostics if d.get(key) == value)


def run_schedule(client: Client, send, frames: dict[str, list]) -> None:
    """Play SCHEDULE: at each step every face due sends its next frame; waits ~15 ms a step."""
    cursor = dict.fromkeys(frames, 0)
    for step in range(max(max(s) for s in SCHEDULE.values()) + 1):
        for face, steps in SCHEDULE.items():
            if step in steps:
                send(face, *frames[face][cursor[face]])
                cursor[face] += 1
        client.spin(0.015)


def assert_leading_frames_only_missing(received: dict, face_messages: list) -> None:
    """A face's output publisher is created at its first message, so the first estimates can go out
    before the test's subscription matched it (volatile QoS); after that, none may be missing."""
    stamps = [stamp_ns for stamp_ns, _ in face_messages]
    assert sorted(received) == stamps[len(stamps) - len(received) :]
    assert len(received) >= len(stamps) // 2


def node_with(context, **params) -> FilterNode:
    overrides = [
        Parameter("diagnostics_period_s", value=0.1),
        Parameter("face_timeout_s", value=TIMEOUT_S),
    ]
    overrides += [
        Parameter(name.replace("__", "."), value=value) for name, value in params.items()
    ]
    if params.get("model", "").startswith("rigid_head"):
        return HeadPoseNode("head_pose_node", context=context, parameter_overrides=overrides)
    return FilterNode(None, "filter_node", context=context, parameter_overrides=overrides)


def test_namespace_three_faces_each_equal_to_a_single_face_run_and_dropped_after_timeout(
    ros_context,
):
    node = node_with(
        ros_context,
        face_id_source="namespace",
        face_discovery_period_s=0.05,
        filter_type="ukf",
        model="constant_velocity",
    )
    client = Client(ros_context, node)
    frames = {face: face_frames(face, steps) for face, steps in SCHEDULE.items()}
    publishers = {}
    for face in SCHEDULE:
        publishers[face] = client.client.create_publisher(
            PointCloud2, f"/humans/faces/{face}/landmarks/measured", QOS
        )
        client.listen(
            face,
            f"/humans/faces/{face}/landmarks/filtered",
            PointCloud2,
            lambda m: cloud_to_points(m, ("x", "y", "z", "var_x", "var_y", "var_z")),
        )
    spin_until(
        client.executor,
        lambda: all(p.get_subscription_count() >= 1 for p in publishers.values()),
        what="the node subscribed to every face's topic",
    )
    assert node.faces.entries == {}  # discovered, but no face before its first message

    def send(face, stamp_ns, z):
        publishers[face].publish(landmarks_to_cloud(z, stamp_ns, "camera_optical_frame"))

    run_schedule(client, send, frames)
    # a vanished at step 19, b at 29, c at 39: each is dropped face_timeout_s after its last
    # message.
    diagnostics = client.wait_diagnostics("faces_dropped", "3", timeout_s=15.0)
    assert diagnostics["faces_created"] == "3" and diagnostics["faces_active"] == "0"
    assert max(int(d.get("faces_active", 0)) for d in client.diagnostics) >= 2  # they did overlap
    assert diagnostics["received"] == str(sum(map(len, SCHEDULE.values())))
    assert node.faces.entries == {}
    assert all(
        client.client.count_publishers(f"/humans/faces/{f}/landmarks/filtered") == 0
        for f in SCHEDULE
    )
    # per-face topics under /humans/faces: profile auto is real_faces, and each face's outputs
    # are a single-face run of what that profile builds
    from face_filter.pipeline.landmarks import (
        landmark_params,
        landmark_settings,
        make_landmark_tracker,
    )
    from face_filter.pipeline.profiles import apply_profile

    assert node.profile.name == "real_faces"
    values = {"filter_type": "ukf", "model": "constant_velocity", "n_landmarks": N}
    values = apply_profile(values, "real_faces", "landmarks", landmark_params())
    for face, face_messages in frames.items():
        oracle = make_landmark_tracker(landmark_settings(values))
        received = client.outputs[face]
        assert_leading_frames_only_missing(received, face_messages)
        for stamp_ns, z in face_messages:
            oracle.process(z, stamp_ns)
            if stamp_ns in received:
                expected = np.hstack(
                    [oracle.filter.positions, oracle.filter.position_variances]
                ).astype(np.float32)
                np.testing.assert_array_equal(received[stamp_ns].astype(np.float32), expected)


def test_frame_id_pose_faces_each_equal_to_a_single_face_run_and_dropped(ros_context):
    node = node_with(
        ros_context, face_id_source="frame_id", model="rigid_head_3d", filter_type="ekf"
    )
    client = Client(ros_context, node)
    db = open_database()
    frame_of = {"a": "face_a", "b": "cam_left/face_b", "c": "face_c"}
    frames = {}
    for video, (face, steps) in enumerate(SCHEDULE.items(), start=1):
        z = gaussian_measurements(
            ground_truth_m(db, 1, video)[: len(steps)], 0.001, 0, 1, video, [0]
        )[0]
        frames[face] = [
            (T0_NS + k * FRAME_NS, zk.astype(np.float32).astype(float)) for k, zk in zip(steps, z)
        ]
        client.listen(
            face,
            f"/humans/faces/{face}/head_pose",
            PoseWithCovarianceStamped,
            lambda m: (m.header.frame_id, *pose_from_message(m)),
        )
    pub = client.client.create_publisher(PointCloud2, "landmarks/measured", QOS)
    spin_until(client.executor, lambda: pub.get_subscription_count() >= 1, what="matching")

    def send(face, stamp_ns, z):
        pub.publish(landmarks_to_cloud(z, stamp_ns, frame_of[face]))

    pub.publish(
        landmarks_to_cloud(frames["a"][0][1], T0_NS, "camera_optical_frame")
    )  # names no face: rejected
    run_schedule(client, send, frames)
    diagnostics = client.wait_diagnostics("faces_dropped", "3", timeout_s=15.0)
    assert diagnostics["faces_created"] == "3" and diagnostics["rejected"] == "1"
    model_m = db.face_model(1) / 1000.0
    for face, face_messages in frames.items():
        oracle = LandmarkTracker(make_pose_filter("ekf", PoseFilterConfig(), model_m))
        received = client.outputs[face]
        assert_leading_frames_only_missing(received, face_messages)
        for stamp_ns, z in face_messages:
            oracle.process(z, stamp_ns)
            if stamp_ns in received:
                frame_id, T, q, cov = received[stamp_ns]
                assert frame_id == ("cam_left" if face == "b" else "camera_optical_frame")
                np.testing.assert_allclose(T, oracle.filter.position_m, rtol=1e-12)
                np.testing.assert_allclose(q, oracle.filter.quat, rtol=0, atol=1e-12)
                np.testing.assert_allclose(
                    cov, oracle.filter.pose_covariance, rtol=1e-9, atol=1e-20
                )


def test_a_new_face_beyond_max_faces_is_rejected_and_counted(ros_context):
    node = node_with(ros_context, face_id_source="frame_id", max_faces=1)
    client = Client(ros_context, node)
    client.listen("a", "/humans/faces/a/landmarks/filtered", PointCloud2, cloud_to_points)
    pub = client.client.create_publisher(PointCloud2, "landmarks/measured", QOS)
    spin_until(client.executor, lambda: pub.get_subscription_count() >= 1, what="matching")
    (s0, z0), (s1, z1) = face_frames("a", range(2))
    pub.publish(landmarks_to_cloud(z0, s0, "face_a"))
    pub.publish(landmarks_to_cloud(z1, s0, "face_b"))  # a second face: over the limit
    pub.publish(landmarks_to_cloud(z1, s1, "face_a"))
    diagnostics = client.wait_diagnostics("received", "3")
    assert diagnostics["rejected"] == "1" and diagnostics["faces_created"] == "1"
    assert (
        list(node.faces.entries) == ["a"] and node.faces.entries["a"].tracker.counts.updated == 1
    )
    assert "max_faces" in node.last_rejection
