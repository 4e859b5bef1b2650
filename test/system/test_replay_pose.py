"""`face-filter replay` with the rigid-head models: /landmarks/filtered, /head_pose and
/head_pose/transform equal, field for field (floats exactly), what a live head_pose_node with the
same parameter file publishes for the same bag."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from ros_env import spin_until, wait_until_matched_by
from sensor_msgs.msg import PointCloud2

from face_filter.cli import main
from face_filter.core.pose.models import project
from face_filter.data.noise import pixel_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.io.bag import Rosbag2Writer, iter_bag_messages
from face_filter.io.pointcloud import landmarks_to_cloud, pixels_to_cloud
from face_filter.nodes.common import landmark_qos
from face_filter.tools.replay import read_params_file, replay_bag, replay_settings

MEASURED_2D = "/landmarks/measured_2d"
OUTPUTS = {
    "/landmarks/filtered": PointCloud2,
    "/head_pose": PoseWithCovarianceStamped,
    "/head_pose/transform": TransformStamped,
}
T0_NS = 1_700_000_000_000_000_000
PARAMS = """\
head_pose_node:
  ros__parameters:
    filter_type: ukf
    model: rigid_head_2d
    pose:
      pixel_noise_std: 1.5
      ukf:
        alpha: 0.5
    face_id: "7"
"""


@pytest.fixture
def bag_2d(tmp_path) -> Path:
    """40 frames of user 1 video 1 as 2D measurements (1.5 px noise), one malformed, one stale."""
    db = open_database()
    camera = db.camera()
    truth_px = project(ground_truth_m(db, 1, 1)[:40], camera.focal_length, camera.principal_point)
    pixels = pixel_measurements(truth_px, 1.5, 0, 1, 1, [0])[0]
    with Rosbag2Writer(tmp_path / "input") as writer:
        writer.add_topic(MEASURED_2D, "sensor_msgs/msg/PointCloud2")
        for k, px in enumerate(pixels):
            stamp_ns = T0_NS + k * 33_333_333
            cloud = pixels_to_cloud(px, stamp_ns, "camera_optical_frame")
            writer.write(MEASURED_2D, serialize_message(cloud), stamp_ns)
            if k == 10:
                bad = landmarks_to_cloud(
                    np.zeros((54, 3)), stamp_ns + 1, "camera_optical_frame"
                )  # no u, v
                writer.write(MEASURED_2D, serialize_message(bad), stamp_ns + 1)
            if k == 20:
                writer.write(MEASURED_2D, serialize_message(cloud), stamp_ns + 1)  # stale
    return tmp_path / "input"


def test_pose_replay_equals_the_live_node_field_for_field(tmp_path, bag_2d, ros_env, launch):
    params = tmp_path / "params.yaml"
    params.write_text(PARAMS)
    settings = replay_settings("ukf", read_params_file(params, "head_pose_node"), "head_pose_node")
    result = replay_bag(bag_2d, tmp_path / "out", settings)
    assert (result.measurements, result.estimates, result.rejected) == (42, 40, 1)
    assert result.tracker_counts.dropped_stale == 1
    replayed = {
        topic: [m.data for m in iter_bag_messages(tmp_path / "out", [topic])] for topic in OUTPUTS
    }
    assert {topic: len(v) for topic, v in replayed.items()} == dict.fromkeys(OUTPUTS, 40)
    node = launch("head_pose_node", "--ros-args", "--params-file", str(params))
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        live = _play(context, [m.data for m in iter_bag_messages(bag_2d, [MEASURED_2D])])
    finally:
        context.try_shutdown()
    assert node.proc.poll() is None, node.stderr()
    for topic, msg_type in OUTPUTS.items():  # equal messages: every field, float and byte
        assert len(live[topic]) == len(replayed[topic]) == 40, topic
        assert [deserialize_message(m, msg_type) for m in live[topic]] == [
            deserialize_message(m, msg_type) for m in replayed[topic]
        ], topic
    assert (
        deserialize_message(replayed["/head_pose/transform"][0], TransformStamped).child_frame_id
        == "face_7"
    )


def _play(context: Context, measurements: list[bytes]) -> dict[str, list[bytes]]:
    """Publish raw CDR on landmarks/measured_2d; collect the node's outputs as CDR bytes."""
    client = Node("pose_replay_player", context=context)
    qos = landmark_qos("reliable", 100)
    publisher = client.create_publisher(PointCloud2, "landmarks/measured_2d", qos)
    received: dict[str, list[bytes]] = {topic: [] for topic in OUTPUTS}
    for topic, msg_type in OUTPUTS.items():
        client.create_subscription(
            msg_type, topic, lambda m, t=topic: received[t].append(serialize_message(m)), qos
        )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    spin_until(
        executor,
        lambda: publisher.get_subscription_count() >= 1,
        timeout_s=30.0,
        what="head_pose_node",
    )
    wait_until_matched_by(executor, client, "head_pose_node")
    for data in measurements:
        publisher.publish(data)
    assert publisher.wait_for_all_acked(Duration(seconds=20)), "measurements not acknowledged"
    spin_until(
        executor,
        lambda: all(len(v) >= 40 for v in received.values()),
        timeout_s=30.0,
        what="40 of each",
    )
    executor.shutdown()
    client.destroy_node()
    return received


def test_pose_replay_errors(tmp_path, bag_2d, capsys):
    params = tmp_path / "p.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    model: rigid_head_3d\n    face_id_source: frame_id\n"
    )
    base = ["replay", str(bag_2d), "--filter", "ekf", "--params-file", str(params), "--out"]
    assert main([*base, str(tmp_path / "a")]) == 2
    params.write_text("/**:\n  ros__parameters:\n    model: rigid_head_3d\n")
    assert main([*base, str(tmp_path / "b")]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 2 and "replay runs one face" in errors[0]
    assert "/landmarks/measured is not in the bag" in errors[1]


def test_replay_filter_is_the_pose_nodes_filter_type_unless_the_file_sets_one():
    """head_pose_node has no ekf/ukf presets: --filter picks its filter_type, and a file that
    names another one is an error naming the parameter."""
    values = {"model": "rigid_head_3d"}
    for kind in ("ekf", "ukf"):
        assert replay_settings(kind, values, "head_pose_node").settings.filter_type == kind
    with pytest.raises(ValueError, match="'filter_type' = 'ekf': replay --filter ukf"):
        replay_settings("ukf", {**values, "filter_type": "ekf"}, "head_pose_node")


@pytest.mark.parametrize(
    "topic, line",
    [
        (
            "/humans/faces/f0/landmarks/measured_2d",
            "the 54-point mean face (face_model.source mean)",
        ),
        (MEASURED_2D, "user 1 of the embedded synthetic database (face_model.source dataset)"),
    ],
)
def test_pose_replay_says_the_face_model_in_force(tmp_path, capsys, topic, line):
    """A detect bag's face topic (profile real_faces) is posed with the layout's mean face, the
    synthetic publisher's with the reproduction's user 1; one line says which."""
    db = open_database()
    camera = db.camera()
    truth_px = project(ground_truth_m(db, 1, 1)[:5], camera.focal_length, camera.principal_point)
    with Rosbag2Writer(tmp_path / "input") as writer:
        writer.add_topic(topic, "sensor_msgs/msg/PointCloud2")
        for k, px in enumerate(truth_px):
            stamp_ns = T0_NS + k * 33_333_333
            cloud = pixels_to_cloud(px, stamp_ns, "camera_optical_frame")
            writer.write(topic, serialize_message(cloud), stamp_ns)
    args = ["replay", str(tmp_path / "input"), "--filter", "ekf", "-p", "model:=rigid_head_2d"]
    args += ["--measured-topic", topic, "--out", str(tmp_path / "out")]
    assert main(args) == 0
    printed = capsys.readouterr().out.splitlines()
    assert f"face-filter replay: face model: {line}" in printed
