"""What the replay tests share: the input bag (measurements with an occluded landmark, a malformed
message, a stale stamp and a jump back; an unrelated topic), the ukf_node parameter file, and
replay's estimates of them; the fixtures ``input_bag`` and ``params_file`` (a test module takes
them by name: ``input_bag = replay_bags.input_bag``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

from face_filter.io.bag import Rosbag2Writer, iter_bag_messages
from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.tools.replay import read_params_file, replay_bag, replay_settings

N = 54
T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
CLOUD, ARRAY = "sensor_msgs/msg/PointCloud2", "std_msgs/msg/Float64MultiArray"
MEASURED, FILTERED, OTHER = "/landmarks/measured", "/landmarks/filtered", "/evaluation/mse"
FIELDS = ("x", "y", "z", "var_x", "var_y", "var_z")
PARAMS = """\
/**:
  ros__parameters:
    measurement_noise_std: 0.002
    ukf:
      alpha: 0.5
      kappa: 1.0
    use_sim_time: false
publisher_node:
  ros__parameters:
    fps: 30.0
ukf_node:
  ros__parameters:
    ukf.beta: 3.0
    process_noise_std: 0.001
"""


def measurement_stamps_ns() -> list[int]:
    """30 frames, then a repeated stamp (dropped as stale), then a jump back of 2 s (a reset)."""
    stamps = [T0_NS + k * FRAME_NS for k in range(30)]
    return stamps + [stamps[-1], stamps[-1] - 2_000_000_000, stamps[-1] - 2_000_000_000 + FRAME_NS]


def input_messages() -> list[tuple[str, str, int, bytes]]:
    """Measurements (one landmark occluded in each; message 5 malformed) and an unrelated topic."""
    rng = np.random.default_rng(11)
    base = rng.normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    messages = []
    for k, stamp_ns in enumerate(measurement_stamps_ns()):
        z = base + 0.001 * k + rng.normal(0.0, 0.002, (N, 3))
        z[k % N] = np.nan
        cloud = landmarks_to_cloud(z[:-1] if k == 5 else z, stamp_ns, "camera_optical_frame")
        log_ns = T0_NS + k * FRAME_NS + 500_000
        messages.append((MEASURED, CLOUD, log_ns, serialize_message(cloud)))
        messages.append(
            (OTHER, ARRAY, log_ns + 1, serialize_message(Float64MultiArray(data=[k / 3])))
        )
    return messages


def write_input_bag(folder: Path) -> Path:
    """The input bag (module docstring) as a new rosbag2 folder."""
    with Rosbag2Writer(folder) as writer:
        writer.add_topic(MEASURED, CLOUD)
        writer.add_topic(OTHER, ARRAY)
        for topic, _, log_ns, data in input_messages():
            writer.write(topic, data, log_ns)
    return folder


def write_params_file(path: Path) -> Path:
    path.write_text(PARAMS)
    return path


@pytest.fixture
def input_bag(tmp_path) -> Path:
    """The input bag of the module docstring in the test's folder."""
    return write_input_bag(tmp_path / "input")


@pytest.fixture
def params_file(tmp_path) -> Path:
    """The ukf_node parameter file (:data:`PARAMS`) in the test's folder."""
    return write_params_file(tmp_path / "params.yaml")


def replayed_estimates(bag: Path, out: Path, params_file: Path | None = None) -> list[PointCloud2]:
    values = read_params_file(params_file, "ukf_node") if params_file else {}
    replay_bag(bag, out, replay_settings("ukf", values, "ukf_node"))
    return [deserialize_message(m.data, PointCloud2) for m in iter_bag_messages(out, [FILTERED])]


#: filter_node parameter files of the filter types replay must equal the node on.
FILTER_NODE_PARAMS = {
    "hybrid": """\
/**:
  ros__parameters:
    measurement_noise_std: 0.002
filter_node:
  ros__parameters:
    filter_type: hybrid
    measurement_noise_std: 0.001     # overconfident for the 2 mm noise: the band and the gate act
    model: constant_velocity
    acceleration_noise_std: 0.25
    gating:
      probability: 0.9999
      reacquire_frames: 2
    robust: {huber_k: 1.5}
    hybrid:
      switch_to_ekf_nis: 1.5
      switch_to_ukf_nis: 1.1
""",
    "one_euro": """\
filter_node:
  ros__parameters:
    filter_type: one_euro
    one_euro:
      min_cutoff: 0.5
      beta: 60.0
      d_cutoff: 1.0
      scale_by_face_size: true
""",
}
