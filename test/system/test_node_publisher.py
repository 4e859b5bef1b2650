"""publisher_node as a subprocess: stamps, exact ground truth and noise, pacing, looping, exit."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from ros_env import DEEP_HISTORY, ros_args, spin_until
from sensor_msgs.msg import PointCloud2

from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.noise import standard_normal_noise
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.io.pointcloud import cloud_stamp_ns, cloud_to_points
from face_filter.nodes.common import landmark_qos

FPS = 30.0


@pytest.fixture(scope="module")
def truth_m() -> np.ndarray:
    """Ground truth of the embedded user 1, video 1 (T, 54, 3) m."""
    return ground_truth_m(open_database(), 1, 1)


class Listener:
    """A test node recording both publisher topics: (stamp_ns, points float32, frame_id) per
    message, and the wall-clock time each truth message reached its callback."""

    def __init__(self, context) -> None:
        self.node = Node("publisher_test_listener", context=context)
        self.received: dict[str, list[tuple[int, np.ndarray, str]]] = {"truth": [], "measured": []}
        self.truth_received_ns: list[int] = []
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def subscribe(self) -> None:
        qos = landmark_qos("reliable", DEEP_HISTORY)
        for key, topic in (
            ("truth", "landmarks/ground_truth"),
            ("measured", "landmarks/measured"),
        ):
            self.node.create_subscription(
                PointCloud2, topic, lambda msg, key=key: self._on(key, msg), qos
            )

    def _on(self, key: str, msg: PointCloud2) -> None:
        if key == "truth":
            self.truth_received_ns.append(time.time_ns())
        self.received[key].append(
            (cloud_stamp_ns(msg), cloud_to_points(msg).astype(np.float32), msg.header.frame_id)
        )

    def wait_for(self, count: int, timeout_s: float = 60.0) -> None:
        spin_until(
            self.executor,
            lambda: min(map(len, self.received.values())) >= count,
            timeout_s,
            what=f"{count} frames on both topics",
        )

    def wait_for_publisher(self) -> None:
        spin_until(
            self.executor,
            lambda: self.node.count_publishers("/landmarks/measured") >= 1,
            20.0,
            what="the publisher in the graph",
        )

    def stamps(self, key: str) -> np.ndarray:
        return np.array([s for s, _, _ in self.received[key]], dtype=np.int64)

    def points(self, key: str) -> np.ndarray:
        return np.stack([p for _, p, _ in self.received[key]])


def expected_measured(
    truth_m: np.ndarray, sigma: float, seed: int, realization: int
) -> np.ndarray:
    """truth + σ·standard_normal_noise(seed, 1, 1, realization), as the message carries it."""
    return (
        truth_m + sigma * standard_normal_noise(seed, 1, 1, realization, truth_m.shape)
    ).astype(np.float32)


def test_rate_scale_0_lossless_exact_truth_noise_and_stamps(ros_context, launch, truth_m):
    listener = Listener(ros_context)
    proc = launch(
        "publisher_node",
        *ros_args(rate_scale=0.0, seed=5, noise_std=0.002, wait_for_subscribers=1),
    )
    listener.wait_for_publisher()  # subscribe only now: the publisher must have waited for us
    listener.subscribe()
    n_frames = truth_m.shape[0]
    listener.wait_for(n_frames)
    assert proc.wait(timeout_s=30) == 0  # exits by itself after the last frame
    listener.executor.spin_once(timeout_sec=0.1)
    stamps = listener.stamps("truth")
    assert len(stamps) == n_frames and len(listener.stamps("measured")) == n_frames
    np.testing.assert_array_equal(stamps, frame_stamps_ns(n_frames, FPS, start_ns=int(stamps[0])))
    np.testing.assert_array_equal(listener.stamps("measured"), stamps)
    assert {f for _, _, f in listener.received["truth"]} == {"camera_optical_frame"}
    np.testing.assert_array_equal(listener.points("truth"), truth_m.astype(np.float32))
    expected = expected_measured(truth_m, 0.002, seed=5, realization=0)
    np.testing.assert_allclose(listener.points("measured"), expected, rtol=2.0**-23, atol=0.0)
    noise_m = listener.points("measured").astype(float) - listener.points("truth").astype(float)
    np.testing.assert_allclose(
        noise_m, 0.002 * standard_normal_noise(5, 1, 1, 0, truth_m.shape), rtol=0.0, atol=2e-7
    )


def test_loop_continues_stamps_with_next_noise_realization(ros_context, launch, truth_m):
    listener = Listener(ros_context)
    listener.subscribe()
    proc = launch(
        "publisher_node",
        *ros_args(rate_scale=0.0, loop=True, seed=1, wait_for_subscribers=1, frame_id="cam"),
    )
    n_frames = truth_m.shape[0]
    listener.wait_for(n_frames + 20)
    assert proc.stop(signal.SIGINT) == 0
    stamps = listener.stamps("measured")[: n_frames + 20]
    np.testing.assert_array_equal(
        stamps, frame_stamps_ns(n_frames + 20, FPS, start_ns=int(stamps[0]))
    )
    second_loop = listener.points("measured")[n_frames : n_frames + 20]
    expected = expected_measured(truth_m, 0.001, seed=1, realization=1)[:20]
    np.testing.assert_allclose(second_loop, expected, rtol=2.0**-23, atol=0.0)
    assert {f for _, _, f in listener.received["measured"]} == {"cam"}


def test_rate_scale_paces_by_the_clock(ros_context, launch, truth_m):
    """Frame k is stamped start + k/fps and published no earlier than start + k/(fps·rate_scale)
    (the stamps and this process's receipt times share the system clock): no frame arrives early,
    and load can only make frames late, so the lower bound is exact and the upper one has slack."""
    rate_scale = 10.0
    listener = Listener(ros_context)
    listener.subscribe()
    proc = launch("publisher_node", *ros_args(rate_scale=rate_scale, wait_for_subscribers=1))
    listener.wait_for(truth_m.shape[0])
    assert proc.wait(timeout_s=20) == 0
    stamps_ns = listener.stamps("truth")
    frame = np.arange(truth_m.shape[0])
    np.testing.assert_array_equal(stamps_ns - stamps_ns[0], np.round(frame * 1e9 / FPS))
    play_s = (np.array(listener.truth_received_ns) - stamps_ns[0]) * 1e-9
    earliest_s = frame / FPS / rate_scale
    assert np.min(play_s - earliest_s) > -0.005, "a frame arrived before its scaled play time"
    assert play_s[-1] < earliest_s[-1] + 3.0


def test_bad_dataset_is_a_one_line_error(launch, tmp_path):
    proc = launch("publisher_node", *ros_args(dataset=str(tmp_path / "no_such_upna")))
    assert proc.wait(timeout_s=20) != 0
    lines = proc.stderr().strip().splitlines()
    assert len(lines) == 1 and "dataset" in lines[0] and "no_such_upna" in lines[0]


def test_invalid_parameter_names_its_range(launch):
    proc = launch("publisher_node", *ros_args(rate_scale=-1.0))
    assert proc.wait(timeout_s=20) != 0
    assert "rate_scale" in proc.stderr() and "[0.0, 1000.0]" in proc.stderr()


def test_publish_2d_projects_truth_with_the_dataset_camera_and_the_pose2d_noise(
    ros_context, launch, truth_m
):
    """landmarks/measured_2d = π(truth) + σ_px ε, ε of the pose2d experiment's pixel stream
    (realization 0)."""
    from face_filter.core.pose.models import project
    from face_filter.data.noise import pixel_measurements
    from face_filter.io.pointcloud import cloud_to_pixels
    from face_filter.research.pose import (
        default_pose_setup,
        load_user_groups,
        simulate_measurements,
    )

    listener = Listener(ros_context)
    listener.received["measured_2d"] = []
    node = listener.node
    node.create_subscription(
        PointCloud2,
        "landmarks/measured_2d",
        lambda msg: listener.received["measured_2d"].append(
            (
                cloud_stamp_ns(msg),
                cloud_to_pixels(msg, expected_count=54).astype(np.float32),
                msg.header.frame_id,
            )
        ),
        landmark_qos("reliable", 100),
    )
    listener.subscribe()
    proc = launch(
        "publisher_node",
        *ros_args(
            rate_scale=0.0, seed=3, publish_2d=True, pixel_noise_std=1.5, wait_for_subscribers=1
        ),
    )
    n_frames = truth_m.shape[0]
    listener.wait_for(n_frames)
    assert proc.wait(timeout_s=30) == 0
    np.testing.assert_array_equal(listener.stamps("measured_2d"), listener.stamps("truth"))
    db = open_database()
    camera = db.camera()
    truth_px = project(truth_m, camera.focal_length, camera.principal_point)
    # The dataset's own 2D annotation is this projection (to its 1e-4 px rounding): the camera is
    # right.
    assert np.max(np.abs(truth_px - db.landmarks_2d(1, 1))) < 1e-3
    pixels = listener.points("measured_2d")
    expected = pixel_measurements(truth_px, 1.5, 3, 1, 1, [0])[0]
    np.testing.assert_array_equal(pixels, expected.astype(np.float32))
    # ... and exactly what the offline pose2d experiment draws for (seed 3, user 1, video 1,
    # realization 0).
    setup = default_pose_setup("pose2d")
    data = next(d for d in load_user_groups(db, 1, [1]))
    offline = simulate_measurements(setup, data, camera, 1.5, 1, 3)[0, 0]
    np.testing.assert_allclose(pixels, offline, rtol=2.0**-23, atol=1e-9)


def test_rate_scale_0_without_a_subscriber_waits_then_gives_up_with_one_line(launch):
    proc = launch("publisher_node", *ros_args(rate_scale=0.0, subscriber_timeout_s=1.0))
    assert proc.wait(timeout_s=30) == 1
    errors = [line for line in proc.stderr().splitlines() if "ERROR" in line]
    assert len(errors) == 1 and "subscriber_timeout_s = 1.0 s" in errors[0], errors
    assert "published" not in proc.stderr()
