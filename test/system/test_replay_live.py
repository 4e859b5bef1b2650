"""`face-filter replay` against the live nodes: the bag's measurement bytes published to a node
started with the same parameter file give, byte for byte, replay's estimates (ukf_node, and
filter_node as hybrid and as one_euro), and both warn alike about what the node ignores."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import replay_bags
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from replay_bags import (
    FIELDS,
    FILTER_NODE_PARAMS,
    FILTERED,
    MEASURED,
    N,
    input_messages,
    measurement_stamps_ns,
    replayed_estimates,
)
from ros_env import spin_until, wait_until_matched_by
from sensor_msgs.msg import PointCloud2

from face_filter.core.filters.one_euro import OneEuroConfig
from face_filter.io.bag import (
    iter_bag_messages,
)
from face_filter.io.pointcloud import cloud_stamp_ns, cloud_to_points
from face_filter.nodes.common import landmark_qos
from face_filter.tools.replay import read_params_file, replay_bag, replay_settings

input_bag, params_file = replay_bags.input_bag, replay_bags.params_file  # the fixtures


def test_replay_equals_the_live_ukf_node_byte_for_byte(
    tmp_path, input_bag, params_file, ros_env, launch
):
    """The bag's measurement bytes published to a ukf_node subprocess started with the same
    parameter file: every estimate it publishes equals replay's, header, layout and data bytes."""
    replayed = replayed_estimates(input_bag, tmp_path / "out", params_file)
    live = _live_estimates(launch, ros_env, "ukf_node", params_file, input_bag, len(replayed))
    assert len(live) == len(replayed)
    _assert_same_estimates(live, replayed)


def _live_estimates(
    launch, ros_env, executable: str, params_file: Path, input_bag: Path, count: int
) -> list:
    """The estimates a live node, started with ``params_file``, publishes for the bag's
    measurements."""
    node = launch(executable, "--ros-args", "--params-file", str(params_file))
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        live = _play_through_node(
            context, executable, [m.data for m in iter_bag_messages(input_bag, [MEASURED])], count
        )
    finally:
        context.try_shutdown()
    assert node.proc.poll() is None, node.stderr()
    return live


def _assert_same_estimates(live: list, replayed: list) -> None:
    """Header, layout and data bytes equal, message by message."""
    for got, want in zip(live, replayed):
        assert (got.header, got.fields, got.point_step, got.width, got.is_dense) == (
            want.header,
            want.fields,
            want.point_step,
            want.width,
            want.is_dense,
        )
        assert bytes(got.data) == bytes(want.data)


@pytest.mark.parametrize("filter_type", list(FILTER_NODE_PARAMS))
def test_replay_equals_the_live_filter_node_byte_for_byte(
    tmp_path, input_bag, filter_type, ros_env, launch
):
    """filter_node with filter_type hybrid (gated, Huber, a band) or one_euro (tuned): replay's
    estimates are its bytes, including the NaN variances of One Euro."""
    path = tmp_path / "params.yaml"
    path.write_text(FILTER_NODE_PARAMS[filter_type])
    settings = replay_settings(filter_type, read_params_file(path, "filter_node"), "filter_node")
    tracker = settings.make_step().tracker
    for msg in (
        deserialize_message(data, PointCloud2)
        for topic, _, _, data in input_messages()
        if topic == MEASURED
    ):
        if msg.width == N:
            tracker.process(cloud_to_points(msg), cloud_stamp_ns(msg))
    if (
        filter_type == "hybrid"
    ):  # the options act: gated landmark-updates, restarts, EKF/UKF switches
        assert (
            tracker.filter.gated_total,
            tracker.filter.restarted_total,
            tracker.filter.inner.switches,
        ) == (96, 3, 2)
    else:
        assert tracker.filter.config == OneEuroConfig(0.5, 60.0, 1.0, True)
    replay_bag(input_bag, tmp_path / "out", settings)
    replayed = [
        deserialize_message(m.data, PointCloud2)
        for m in iter_bag_messages(tmp_path / "out", [FILTERED])
    ]
    live = _live_estimates(launch, ros_env, "filter_node", path, input_bag, len(replayed))
    assert len(live) == len(replayed) == len(measurement_stamps_ns()) - 2
    _assert_same_estimates(live, replayed)
    variances = cloud_to_points(replayed[-1], FIELDS)[:, 3:]
    assert np.isnan(variances).all() == (filter_type == "one_euro")


def _play_through_node(
    context: Context, node_name: str, measurements: list[bytes], expected: int
) -> list[PointCloud2]:
    """Publish raw CDR measurements (reliable, depth 100) and collect the estimates of
    ``node_name``."""
    client = Node("replay_test_player", context=context)
    qos = landmark_qos("reliable", 100)
    publisher = client.create_publisher(PointCloud2, "landmarks/measured", qos)
    received: list[PointCloud2] = []
    client.create_subscription(PointCloud2, "landmarks/filtered", received.append, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    spin_until(
        executor, lambda: publisher.get_subscription_count() >= 1, timeout_s=30.0, what=node_name
    )
    wait_until_matched_by(executor, client, node_name)
    for data in measurements:
        publisher.publish(data)
    assert publisher.wait_for_all_acked(Duration(seconds=20)), "measurements not acknowledged"
    spin_until(
        executor, lambda: len(received) >= expected, timeout_s=30.0, what=f"{expected} estimates"
    )
    executor.shutdown()
    client.destroy_node()
    return received


def test_node_and_replay_warn_alike_on_a_misspelt_node_key_and_an_undeclared_name(
    tmp_path, launch
):
    """Both ignore what the node does not declare and say so in one line each."""
    typo = tmp_path / "typo.yaml"
    typo.write_text("ukf_nod:\n  ros__parameters:\n    dt: 0.5\n")
    extra = tmp_path / "extra.yaml"
    extra.write_text("ukf_node:\n  ros__parameters:\n    ukf.alfa: 0.1\n")
    node = launch(
        "ukf_node", "--ros-args", "--params-file", str(typo), "--params-file", str(extra)
    )
    deadline = time.monotonic() + 30.0
    while "ukf filter on" not in node.stderr() and time.monotonic() < deadline:
        time.sleep(0.1)
    node_warnings = [line for line in node.stderr().splitlines() if "WARN" in line]
    replay_warnings: list[str] = []
    values = read_params_file(typo, "ukf_node", replay_warnings.append)
    values |= read_params_file(extra, "ukf_node", replay_warnings.append)
    replay_settings("ukf", values, "ukf_node", replay_warnings.append)
    assert len(node_warnings) == len(replay_warnings) == 2, (node_warnings, replay_warnings)
    assert "ignored parameter(s) ukf.alfa" in node_warnings[0] + node_warnings[1]
    assert f"{typo} has no entry for /ukf_node" in node_warnings[0] + node_warnings[1]
    assert "ignored parameter(s) ukf.alfa" in replay_warnings[1]
    assert f"{typo} has no entry for /ukf_node" in replay_warnings[0]


# -- replay as a tool: no file needed, -p, CameraInfo, the summary ------------------------------
