"""head_pose_node with the rigid-head models: publisher_node (3D / 2D) → head_pose_node →
probe.

The oracle is the offline pose filter driven by ``LandmarkTracker`` on the very float32 messages
the probe received, so head_pose must equal it to float64 rounding; and over the sequence the
filter's rotation error against the ground truth must be below the per-frame baseline's (Kabsch /
PnP) on the same messages.
"""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from pipeline_helpers import pose_from_message
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_env import DEEP_HISTORY, ros_args, spin_until
from sensor_msgs.msg import PointCloud2

from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.geometry.rotations import geodesic_distance_deg, matrix_from_quat
from face_filter.core.metrics import MM_PER_M
from face_filter.core.pose.baselines import kabsch_pose, pnp_gauss_newton
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.data.sequence import open_database
from face_filter.io.pointcloud import (
    cloud_stamp_ns,
    cloud_to_pixels,
    cloud_to_points,
)
from face_filter.nodes.common import landmark_qos
from face_filter.nodes.head_pose_node import HeadPoseNode

SEED = 4
INPUT = {"rigid_head_3d": "landmarks/measured", "rigid_head_2d": "landmarks/measured_2d"}


class Probe:
    """Records the publisher's truth and the input topic, and the filter's outputs, by stamp."""

    def __init__(self, context, model: str, **params) -> None:
        overrides = [
            Parameter("model", value=model),
            Parameter("diagnostics_period_s", value=0.2),
            Parameter("qos_depth", value=DEEP_HISTORY),
        ]
        overrides += [
            Parameter(name.replace("__", "."), value=value) for name, value in params.items()
        ]
        self.node = HeadPoseNode("head_pose_node", context=context, parameter_overrides=overrides)
        self.probe = Node("pose_probe", context=context)
        self.model = model
        qos = landmark_qos("reliable", DEEP_HISTORY)
        self.inputs: dict[int, np.ndarray] = {}
        self.truth: dict[int, np.ndarray] = {}
        self.poses: dict[int, PoseWithCovarianceStamped] = {}
        self.transforms: list[TransformStamped] = []
        self.filtered: dict[int, np.ndarray] = {}
        self.diagnostics: list[dict[str, str]] = []
        decode = cloud_to_pixels if model == "rigid_head_2d" else cloud_to_points
        sub = self.probe.create_subscription
        sub(
            PointCloud2,
            INPUT[model],
            lambda m: self.inputs.__setitem__(cloud_stamp_ns(m), decode(m)),
            qos,
        )
        for topic in set(INPUT.values()) - {INPUT[model]}:
            sub(PointCloud2, topic, lambda m: None, qos)
        sub(
            PointCloud2,
            "landmarks/ground_truth",
            lambda m: self.truth.__setitem__(cloud_stamp_ns(m), cloud_to_points(m)),
            qos,
        )
        sub(
            PoseWithCovarianceStamped,
            "head_pose",
            lambda m: self.poses.__setitem__(cloud_stamp_ns(m), m),
            qos,
        )
        sub(TransformStamped, "head_pose/transform", self.transforms.append, qos)
        sub(
            PointCloud2,
            "landmarks/filtered",
            lambda m: self.filtered.__setitem__(
                cloud_stamp_ns(m), cloud_to_points(m, ("x", "y", "z", "var_x"))
            ),
            qos,
        )
        sub(
            DiagnosticArray,
            "/diagnostics",
            lambda m: self.diagnostics.extend(
                {kv.key: kv.value for kv in s.values} for s in m.status
            ),
            10,
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)

    def wait(self, frames: int, timeout_s: float = 120.0) -> None:
        """Until every subscription the test reads (transforms included) has ``frames``: each is
        its own reader, and one can be a message behind another."""
        received = (self.poses, self.inputs, self.truth, self.filtered, self.transforms)
        spin_until(
            self.executor,
            lambda: min(map(len, received)) >= frames,
            timeout_s,
            what=f"{frames} head poses",
        )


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


@pytest.mark.parametrize(
    "model, kind",
    [
        ("rigid_head_3d", "ekf"),
        ("rigid_head_3d", "ukf"),
        ("rigid_head_2d", "ekf"),
        ("rigid_head_2d", "ukf"),
    ],
)
def test_round_trip_equals_offline_and_beats_the_per_frame_baseline(
    ros_context, launch, sequence, model, kind
):
    n_frames = len(sequence["rotation"])
    probe = Probe(ros_context, model, filter_type=kind)
    two_d = model == "rigid_head_2d"
    launch(
        "publisher_node",
        *ros_args(
            rate_scale=0.0,
            seed=SEED,
            publish_2d=True,
            wait_for_subscribers=1,
            **{
                "wait_for_measured_2d_subscribers" if two_d else "wait_for_measured_subscribers": 2
            },
        ),
    )
    probe.wait(n_frames)
    stamps = sorted(probe.inputs)
    assert len(stamps) == n_frames and sorted(probe.poses) == stamps
    # The offline oracle: the same filter through LandmarkTracker on the received (float32)
    # messages.
    config = PoseFilterConfig(model=model)
    oracle = LandmarkTracker(
        make_pose_filter(kind, config, sequence["model_m"], sequence["camera"])
    )
    rot_err = {"filter": [], "baseline": []}
    for k, stamp_ns in enumerate(stamps):
        z = probe.inputs[stamp_ns]
        oracle.process(z, stamp_ns)
        T, q, cov = pose_from_message(probe.poses[stamp_ns])
        np.testing.assert_allclose(T, oracle.filter.position_m, rtol=1e-12, atol=0)
        np.testing.assert_allclose(q, oracle.filter.quat, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cov, oracle.filter.pose_covariance, rtol=1e-9, atol=1e-20)
        np.testing.assert_allclose(
            probe.filtered[stamp_ns][:, :3], oracle.filter.positions, rtol=2.0**-23
        )
        truth_R = sequence["rotation"][k]
        # Frame k's message is the sequence's frame k: its ground truth is R_k m + T_k.
        np.testing.assert_allclose(
            probe.truth[stamp_ns],
            sequence["model_m"] @ truth_R.T + sequence["position_m"][k],
            rtol=0,
            atol=1e-7,
        )
        rot_err["filter"].append(geodesic_distance_deg(matrix_from_quat(q), truth_R))
        if two_d:
            R, _ = pnp_gauss_newton(
                sequence["model_m"],
                z,
                sequence["camera"].focal_length,
                sequence["camera"].principal_point,
            )
        else:
            R, _ = kabsch_pose(sequence["model_m"], z)
        rot_err["baseline"].append(geodesic_distance_deg(R, truth_R))
    filter_mean, baseline_mean = np.mean(rot_err["filter"]), np.mean(rot_err["baseline"])
    print(
        f"{model} {kind}: mean rotation error filter {filter_mean:.4f} deg, "
        f"baseline {baseline_mean:.4f} deg"
    )
    assert filter_mean < 0.9 * baseline_mean
    # head_pose/transform: child face_0, the same pose; covariance symmetric positive definite.
    transform = probe.transforms[-1]
    assert (
        transform.child_frame_id == "face_0"
        and transform.header.frame_id == "camera_optical_frame"
    )
    last = probe.poses[stamps[-1]]
    assert (transform.transform.rotation.w, transform.transform.translation.z) == (
        last.pose.pose.orientation.w,
        last.pose.pose.position.z,
    )
    assert np.all(np.linalg.eigvalsh(pose_from_message(last)[2]) > 0)
    spin_until(
        probe.executor,
        lambda: any(d.get("updated") == str(n_frames - 1) for d in probe.diagnostics),
        what="diagnostics of the whole sequence",
    )
    final = next(d for d in probe.diagnostics if d.get("updated") == str(n_frames - 1))
    roll, yaw, pitch = (float(v) for v in final["face_0_roll_yaw_pitch_deg"].split())
    np.testing.assert_allclose([roll, yaw, pitch], oracle.filter.upna_angles_deg(), atol=1e-3)


# -- single node, messages from the test
# -----------------------------------------------------------
