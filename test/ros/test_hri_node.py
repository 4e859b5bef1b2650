"""head_pose_node in the ROS4HRI chain, in this process: a hri_face_detect double publishes
/humans/faces/tracked and FacialLandmarks for synthetic faces (one with all 70 points, one with
YuNet's five, one that appears and leaves), head_pose_node tracks them, and a libhri-style /tf
consumer checks face_<id> and gaze_<id> against the truth; the frontal REP-155 quaternion end to
end; the face timeout on sim time (/clock), not wall time."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from hri_double import (
    CAMERA_FRAME,
    FRAME_NS,
    QOS,
    T0_NS,
    YUNET_POINTS,
    Detector,
    SyntheticFace,
    TfConsumer,
    axes_error_deg,
    camera_info,
)
from hri_msgs.msg import FacialLandmarks, IdsList
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_env import spin_until
from rosgraph_msgs.msg import Clock

from face_filter.nodes.head_pose_node import HeadPoseNode

FRAMES = 60
SETTLE = 15  # frames after which a face is compared with the truth (the filter has converged)
APPEARS, LEAVES = 10, 35  # face "c" is listed from APPEARS to LEAVES - 1


def hri_node(context, name="head_pose_node", **params) -> HeadPoseNode:
    overrides = [
        Parameter("model", value="rigid_head_2d"),
        Parameter("hri.input", value=True),
        # synthetic faces with the database's noise: the paper's settings (hri.input alone picks
        # real_faces, whose 8 px R carries MediaPipe's misfit of the mean face)
        Parameter("profile", value="paper"),
        Parameter("diagnostics_period_s", value=0.2),
    ] + [Parameter(k.replace("__", "."), value=v) for k, v in params.items()]
    return HeadPoseNode(name, context=context, parameter_overrides=overrides)


@pytest.fixture
def chain(ros_context):
    # A wrong fallback camera: only camera_info's K can make the poses right.
    node = hri_node(
        ros_context,
        camera__fx=500.0,
        camera__fy=500.0,
        camera__cx=320.0,
        camera__cy=240.0,
        face_timeout_s=30.0,
    )
    detector = Detector(ros_context)
    consumer = TfConsumer(ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (node, detector, consumer):
        executor.add_node(n)
    yield node, detector, consumer, executor
    executor.shutdown()
    for n in (node, detector, consumer):
        n.destroy_node()


def test_three_faces_tf_and_topics_follow_the_tracked_list(chain):
    node, detector, consumer, executor = chain
    spin_until(
        executor,
        lambda: (
            detector.info_pub.get_subscription_count() >= 1
            and detector.tracked_pub.get_subscription_count() >= 1
        ),
        what="head_pose_node subscribed to camera_info and the tracked list",
    )
    info = camera_info()
    detector.info_pub.publish(info)
    spin_until(
        executor,
        lambda: list(node.camera.focal_length) == list(info.k[0:5:4]),
        what="the camera_info intrinsics",
    )
    faces = {
        "a": SyntheticFace.from_database("a", 1, 7),
        "b": SyntheticFace.from_database("b", 2, 8, YUNET_POINTS),
        "c": SyntheticFace.from_database("c", 3, 9),
    }
    filtered: dict[str, list] = {"a": [], "b": [], "c": []}
    for face_id, got in filtered.items():
        consumer.create_subscription(
            FacialLandmarks, f"/humans/faces/{face_id}/landmarks_filtered", got.append, QOS
        )
    seen_topics = {}
    for k in range(FRAMES):
        listed = [faces["a"], faces["b"]] + ([faces["c"]] if APPEARS <= k < LEAVES else [])
        # Each face's landmarks publisher must be matched before its first frame counts.
        for face in listed:
            if face.face_id not in detector.landmark_pubs:
                detector.publish_frame(listed, k, T0_NS + k * FRAME_NS)
                spin_until(
                    executor,
                    lambda f=face.face_id: detector.landmark_pubs[f].get_subscription_count() >= 1,
                    what=f"head_pose_node subscribed to face {face.face_id}",
                )
        detector.publish_frame(listed, k, T0_NS + k * FRAME_NS)
        stamp = T0_NS + k * FRAME_NS
        spin_until(
            executor,
            lambda listed=listed, stamp=stamp: all(
                ("face_" + f.face_id, stamp) in consumer.transforms for f in listed
            ),
            what=f"/tf of frame {k}",
        )
        if k == LEAVES - 1:
            seen_topics = {
                name: consumer.count_publishers(name)
                for name in ("/humans/faces/c/landmarks_filtered", "/humans/faces/c/head_pose")
            }
    # Face c left the list at LEAVES: its face is retired and its topics vanish.
    spin_until(executor, lambda: "c" not in node.faces.entries, what="face c retired")
    spin_until(
        executor,
        lambda: (
            consumer.count_publishers("/humans/faces/c/head_pose") == 0
            and consumer.count_publishers("/humans/faces/c/landmarks_filtered") == 0
        ),
        what="face c's topics gone",
    )
    assert seen_topics == {
        "/humans/faces/c/landmarks_filtered": 1,
        "/humans/faces/c/head_pose": 1,
    }
    assert sorted(node.faces.entries) == ["a", "b"] and node.faces.dropped == 1
    assert not any(
        stamp >= T0_NS + LEAVES * FRAME_NS
        for (child, stamp) in consumer.transforms
        if child == "face_c"
    )

    errors = {}
    for face_id, face in faces.items():
        frames = range(SETTLE, FRAMES) if face_id != "c" else range(APPEARS + SETTLE, LEAVES)
        axes, origin, gaze = [], [], []
        for k in frames:
            stamp = T0_NS + k * FRAME_NS
            o, R = consumer.lookup(CAMERA_FRAME, f"face_{face_id}", stamp)
            go, G = consumer.lookup(CAMERA_FRAME, f"gaze_{face_id}", stamp)
            true_origin, true_axes = face.truth(k)
            axes.append(axes_error_deg(R, true_axes))
            origin.append(1000.0 * np.linalg.norm(o - true_origin))
            # gaze: z along the face's forward axis, x its right, y down; same origin.
            gaze.append(axes_error_deg(G, true_axes @ [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]))
            np.testing.assert_allclose(go, o, atol=1e-9)
        errors[face_id] = (max(axes), max(origin), max(gaze))
    print("max axes error deg, origin error mm, gaze axes error deg:", errors)
    for face_id, (axes_deg, origin_mm, gaze_deg) in errors.items():
        assert axes_deg < 2.0 and gaze_deg < 2.0, (face_id, errors)
        assert origin_mm < 10.0, (face_id, errors)
    # Filtered FacialLandmarks: 70 points in [0, 1], every one seen (c = 1), the image size.
    last = filtered["b"][-1]
    xy = np.array([(p.x, p.y) for p in last.landmarks])
    assert (last.width, last.height) == (1280, 720) and len(last.landmarks) == 70
    assert np.all((xy >= 0) & (xy <= 1)) and all(p.c == 1.0 for p in last.landmarks)
    assert filtered["c"] and filtered["a"]


def test_frontal_face_is_rep155_quaternion_end_to_end(ros_context):
    node = hri_node(ros_context, hri__rep155_pose=True)
    detector = Detector(ros_context)
    consumer = TfConsumer(ros_context)
    poses: list[PoseWithCovarianceStamped] = []
    consumer.create_subscription(
        PoseWithCovarianceStamped, "/humans/faces/f/head_pose", poses.append, QOS
    )
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (node, detector, consumer):
        executor.add_node(n)
    spin_until(executor, lambda: detector.info_pub.get_subscription_count() >= 1, what="matched")
    detector.info_pub.publish(camera_info())
    frontal = SyntheticFace("f", np.tile(np.eye(3), (5, 1, 1)), np.tile([0.0, 0.0, 0.6], (5, 1)))
    detector.publish_frame([frontal], 0, T0_NS)
    spin_until(executor, lambda: detector.landmark_pubs["f"].get_subscription_count() >= 1)
    for k in range(5):
        detector.publish_frame([frontal], k, T0_NS + k * FRAME_NS)
    stamp = T0_NS + 4 * FRAME_NS
    spin_until(executor, lambda: ("gaze_f", stamp) in consumer.transforms, what="frame 4")
    spin_until(executor, lambda: len(poses) >= 4, what="head poses")
    face = consumer.transforms[("face_f", stamp)]
    gaze = consumer.transforms[("gaze_f", stamp)]
    quat = lambda r: [r.x, r.y, r.z, r.w]  # noqa: E731
    np.testing.assert_allclose(quat(face.transform.rotation), [0.5, 0.5, -0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(quat(gaze.transform.rotation), [-0.5, 0.5, -0.5, 0.5], atol=1e-9)
    assert (face.header.frame_id, gaze.header.frame_id) == (CAMERA_FRAME, "face_f")
    sellion = frontal.truth(0)[0]
    t = face.transform.translation
    np.testing.assert_allclose([t.x, t.y, t.z], sellion, atol=1e-5)
    pose = poses[-1].pose
    np.testing.assert_allclose(quat(pose.pose.orientation), [0.5, 0.5, -0.5, 0.5], atol=1e-6)
    p = pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], sellion, atol=1e-5)
    cov = np.array(pose.covariance).reshape(6, 6)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    executor.shutdown()


def test_face_timeout_counts_sim_time_not_wall_time(ros_context):
    timeout_s = 0.5
    node = hri_node(ros_context, face_timeout_s=timeout_s, use_sim_time=True)
    detector = Detector(ros_context)
    clock_pub = detector.create_publisher(Clock, "/clock", 10)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (node, detector):
        executor.add_node(n)

    def set_clock(ns: int) -> None:
        clock_pub.publish(Clock(clock=_time_msg(ns)))
        spin_until(executor, lambda: node.get_clock().now().nanoseconds == ns, what="/clock")

    spin_until(executor, lambda: clock_pub.get_subscription_count() >= 1, what="/clock matched")
    set_clock(T0_NS)
    face = SyntheticFace.from_database("s", 1, 7)
    detector.publish_frame([face], 0, T0_NS)
    spin_until(executor, lambda: detector.landmark_pubs["s"].get_subscription_count() >= 1)
    for k in range(3):
        detector.publish_frame([face], k, T0_NS + k * FRAME_NS)
    spin_until(executor, lambda: node.faces.created == 1 and node.received >= 3, what="3 frames")
    # Twice the timeout of wall time with the sim clock stopped: the face stays.
    deadline = time.monotonic() + 2 * timeout_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    assert list(node.faces.entries) == ["s"] and node.faces.dropped == 0
    # Sim time moves past the timeout: the face is retired though it is still listed.
    set_clock(T0_NS + int(3 * timeout_s * 1e9))
    spin_until(executor, lambda: node.faces.dropped == 1, what="face dropped on sim time")
    assert node.faces.entries == {}
    executor.shutdown()


def test_publish_tracked_lists_the_faces_with_a_pose(ros_context):
    from sensor_msgs.msg import PointCloud2

    from face_filter.data.sequence import ground_truth_m, open_database
    from face_filter.io.pointcloud import landmarks_to_cloud

    node = HeadPoseNode(
        "head_pose_node",
        context=ros_context,
        parameter_overrides=[
            Parameter("model", value="rigid_head_3d"),
            Parameter("face_id_source", value="frame_id"),
            Parameter("hri.publish_tracked", value=True),
        ],
    )
    client = Node("tracked_reader", context=ros_context)
    tracked: list[IdsList] = []
    client.create_subscription(IdsList, "/humans/faces/tracked", tracked.append, 10)
    pub = client.create_publisher(PointCloud2, "landmarks/measured", QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (node, client):
        executor.add_node(n)
    spin_until(
        executor,
        lambda: pub.get_subscription_count() >= 1 and node.tracked_pub.get_subscription_count(),
        what="matched",
    )
    z = ground_truth_m(open_database(), 1, 1)[:3]
    for k in range(3):
        pub.publish(landmarks_to_cloud(z[k], T0_NS + k * FRAME_NS, f"{CAMERA_FRAME}/face_f7"))
    spin_until(executor, lambda: any(m.ids == ["f7"] for m in tracked), what="tracked ['f7']")
    assert all(m.ids in ([], ["f7"]) for m in tracked)
    # A face id no topic can carry is a rejected message, not a dead node.
    pub.publish(landmarks_to_cloud(z[0], T0_NS + 3 * FRAME_NS, f"{CAMERA_FRAME}/face_7"))
    spin_until(executor, lambda: node.rejected == 1, what="face_7 rejected")
    assert "starts with a digit" in node.last_rejection and list(node.faces.entries) == ["f7"]
    executor.shutdown()


def _time_msg(ns: int):
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(ns, 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)
