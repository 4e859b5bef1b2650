"""One output type for every pipeline step: rclpy messages or CDR bytes, measured per message.

In one process, interleaved (every variant once per round, in a rotating order), hot (back to
back) and cold (after a 1/30 s busy gap, as a node at 30 Hz meets its caches): what it costs to
turn a step's numbers into what a node publishes and what replay writes to a bag.

- landmarks, N = 54, 70, 478 (x, y, z + var_x, var_y, var_z): ``message`` builds the rclpy
  PointCloud2 (``io.pointcloud.landmarks_to_cloud``) and publishes it (rclpy converts and the rmw
  serializes); ``bytes`` writes the CDR (``pipeline.landmark_step.estimate_cdr_of``) and publishes
  it serialized. Replay's cost adds ``serialize_message`` to ``message`` and nothing to ``bytes``.
- head pose: PoseWithCovarianceStamped + TransformStamped + a TFMessage of the two REP-155 frames,
  as rclpy messages (the builders ``pipeline.head_pose`` had before it wrote bytes) or as CDR
  (``io.pose_cdr``).

Each publisher has one matched raw subscription in the same process (never spun), so the rmw
writes to a reader as in a node with a listener.

    .venv/bin/python -m bench.nodes.product_output [--quick]
"""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from bench.common import bench_session, log, machine, main_for, ros_context
from bench.nodes import node_step_breakdown

SIZES = (54, 70, 478)


def _header(stamp_ns: int):
    from std_msgs.msg import Header

    header = Header(frame_id="camera_optical_frame")
    header.stamp.sec, header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return header


def _pose_filter(rng: np.random.Generator) -> SimpleNamespace:
    """What the pose builders read of a pose filter."""
    quat = rng.normal(size=4)
    a = rng.normal(size=(6, 6))
    return SimpleNamespace(
        position_m=rng.normal(0.0, 0.1, 3) + [0.0, 0.0, 0.6],
        quat=quat / np.linalg.norm(quat),
        pose_covariance=a @ a.T * 1e-6,
    )


def _variants(node, rng: np.random.Generator) -> dict[str, Any]:
    """``{name: callable(stamp_ns, to_bag)}``: one message's output made and published (and,
    with ``to_bag``, made into the bytes a bag holds)."""
    from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import PointCloud2
    from tf2_msgs.msg import TFMessage

    from face_filter.io.pointcloud import landmarks_to_cloud
    from face_filter.io.pose_cdr import (
        Transform,
        pose_with_covariance_cdr,
        tf_message_cdr,
        transform_stamped_cdr,
    )
    from face_filter.pipeline.landmark_step import estimate_cdr_of

    keep = []

    def publisher(msg_type, topic):
        pub = node.create_publisher(msg_type, topic, 10)
        keep.append(node.create_subscription(msg_type, topic, lambda _: None, 10, raw=True))
        return pub

    variants = {}
    for n in SIZES:
        positions = rng.normal(0.0, 0.05, (n, 3)) + [0.0, 0.0, 0.6]
        variances = np.full((n, 3), 1e-6)
        pub = publisher(PointCloud2, f"cloud_{n}")
        extra = {name: variances[:, i] for i, name in enumerate(("var_x", "var_y", "var_z"))}

        def as_message(stamp_ns, to_bag, pub=pub, positions=positions, extra=extra):
            msg = landmarks_to_cloud(positions, stamp_ns, "camera_optical_frame", extra)
            pub.publish(msg)
            if to_bag:
                serialize_message(msg)

        def as_bytes(stamp_ns, to_bag, pub=pub, positions=positions, variances=variances):
            pub.publish(estimate_cdr_of(positions, variances, _header(stamp_ns)))

        variants[f"landmarks_{n}/message"] = as_message
        variants[f"landmarks_{n}/bytes"] = as_bytes

    def pose_with_covariance(pose_filter, header):  # the rclpy builders the step had before
        msg = PoseWithCovarianceStamped()
        msg.header = header
        (w, x, y, z), position = pose_filter.quat, msg.pose.pose.position
        position.x, position.y, position.z = (float(v) for v in pose_filter.position_m)
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = float(x), float(y), float(z), float(w)
        msg.pose.covariance = np.ascontiguousarray(pose_filter.pose_covariance).reshape(36)
        return msg

    def pose_transform(pose_filter, header, child_frame_id):
        msg = TransformStamped()
        msg.header = header
        msg.child_frame_id = child_frame_id
        (w, x, y, z), t = pose_filter.quat, msg.transform.translation
        t.x, t.y, t.z = (float(v) for v in pose_filter.position_m)
        r = msg.transform.rotation
        r.x, r.y, r.z, r.w = float(x), float(y), float(z), float(w)
        return msg

    pose_filter = _pose_filter(rng)
    pose_pub = publisher(PoseWithCovarianceStamped, "head_pose")
    transform_pub = publisher(TransformStamped, "head_pose/transform")
    tf_pub = publisher(TFMessage, "tf_bench")

    def pose_messages(stamp_ns, to_bag):
        header = _header(stamp_ns)
        pose = pose_with_covariance(pose_filter, header)
        transform = pose_transform(pose_filter, header, "face_0")
        gaze = pose_transform(pose_filter, header, "gaze_0")
        tf = TFMessage(transforms=[transform, gaze])
        pose_pub.publish(pose)
        transform_pub.publish(transform)
        tf_pub.publish(tf)
        if to_bag:
            serialize_message(pose), serialize_message(transform)

    def pose_bytes(stamp_ns, to_bag):
        header = _header(stamp_ns)
        w, x, y, z = pose_filter.quat
        T = pose_filter.position_m
        face = Transform(header, "face_0", T, (x, y, z, w))
        gaze = Transform(header, "gaze_0", T, (x, y, z, w))
        pose_pub.publish(
            pose_with_covariance_cdr(header, T, (x, y, z, w), pose_filter.pose_covariance)
        )
        transform_pub.publish(transform_stamped_cdr(face))
        tf_pub.publish(tf_message_cdr([face, gaze]))

    variants["head_pose/message"] = pose_messages
    variants["head_pose/bytes"] = pose_bytes
    return variants


def measure(variants: dict[str, Any], rounds: int, cold: bool, to_bag: bool) -> dict[str, float]:
    """Median µs per message of each variant over ``rounds`` interleaved rounds."""
    names = list(variants)
    samples: dict[str, list[float]] = {name: [] for name in names}
    for k in range(rounds):
        shift = k % len(names)
        for name in names[shift:] + names[:shift]:
            if cold:
                node_step_breakdown.busy_wait(node_step_breakdown.GAP_S)
            start = time.perf_counter()
            variants[name](1_700_000_000_000_000_000 + k * 33_333_333, to_bag)
            samples[name].append(time.perf_counter() - start)
    return {name: float(np.median(values) * 1e6) for name, values in samples.items()}


def run(quick: bool = False, hot: int | None = None, cold: int | None = None) -> dict[str, Any]:
    from rclpy.node import Node

    hot = hot or (300 if quick else 2000)
    cold = cold or (30 if quick else 300)
    result: dict[str, Any] = {
        "benchmark": "product_output",
        "quick": quick,
        "machine": machine(),
        "unit": "us, median per message",
        "hot_rounds": hot,
        "cold_rounds": cold,
        "cold_gap_s": node_step_breakdown.GAP_S,
    }
    with bench_session() as session, ros_context(session, prompt_heartbeats=False) as context:
        node = Node("product_output_bench", context=context)
        variants = _variants(node, np.random.default_rng(0))
        measure(variants, 100, cold=False, to_bag=True)  # warm-up
        result["publish_hot"] = measure(variants, hot, cold=False, to_bag=False)
        result["publish_cold"] = measure(variants, cold, cold=True, to_bag=False)
        result["replay_hot"] = measure(variants, hot, cold=False, to_bag=True)
        node.destroy_node()
    regimes = ("publish_hot", "publish_cold", "replay_hot")
    lines = [f"{'us':<26}" + "".join(f"{r:>14}" for r in regimes)]
    for name in variants:
        lines.append(f"{name:<26}" + "".join(f"{result[r][name]:>14.1f}" for r in regimes))
    log("\n".join(lines))
    return result


def build_parser():
    return node_step_breakdown.build_parser(__doc__, "rounds")


if __name__ == "__main__":
    main_for(run, build_parser)
