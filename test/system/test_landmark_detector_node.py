"""landmark_detector_node: the detector live, from a video file and from an Image topic.

The video is the one ``face-filter detect``'s test makes (scikit-image's astronaut photograph for
12 frames, then 6 black frames, 25 fps). The node's stream of it must hold exactly the landmarks
``face-filter detect`` writes into its bag. The tests that run the face mesh need the detector
environment and are skipped without it; the start-up and restart tests use a stand-in child.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from hri_msgs.msg import IdsList
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from ros_env import ros_args, spin_until
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from test_detector_cli import BLANK_FRAMES, FACE_FRAMES, FPS, MAKE_VIDEO

from face_filter.detector.command import default_detector_python
from face_filter.io.pointcloud import PIXEL_FIELDS, cloud_to_points
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.nodes import landmark_detector_node as node_module

DETECTOR_PYTHON = default_detector_python()
needs_detector = pytest.mark.skipif(
    not DETECTOR_PYTHON.exists(),
    reason="no detector environment (.venv-detector): run `make detector`",
)
NODE = "landmark_detector_node"
MEASURED = "/humans/faces/f00000/landmarks/measured"
FLAT = "/humans/faces/f00000/landmarks/measured_2d"
CAMERA_INFO = "/camera/camera_info"
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _stand_in_child(folder, body: str):
    path = folder / "python"
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(0o755)
    return path


def test_missing_detector_environment_is_one_line(launch, tmp_path):
    video = tmp_path / "clip.mp4"
    video.write_bytes(b"not read")
    proc = launch(NODE, *ros_args(source=str(video), detector_python="/nope/python"))
    assert proc.wait(timeout_s=30) == 2
    assert proc.stderr().strip().splitlines() == [
        "landmark_detector_node: error: invalid parameter 'detector_python' = '/nope/python': "
        "no detector environment (/nope/python is missing): run `make detector` first, "
        "or set detector_python"
    ]
    proc = launch(NODE, *ros_args(source=str(tmp_path / "missing.mp4")))
    assert proc.wait(timeout_s=30) == 2
    lines = proc.stderr().strip().splitlines()
    assert len(lines) == 1 and "'source'" in lines[0] and "no such file" in lines[0]


def test_a_dying_child_is_restarted_then_the_node_exits_with_one_line(launch, tmp_path):
    video = tmp_path / "clip.mp4"
    video.write_bytes(b"not read")
    child = _stand_in_child(tmp_path, "echo 'no face mesh here' >&2\nexit 3")
    proc = launch(NODE, *ros_args(source=str(video), detector_python=str(child), max_restarts=2))
    assert proc.wait(timeout_s=60) == 1
    lines = proc.stderr().strip().splitlines()
    assert sum("restart 1 of 2" in line for line in lines) == 1
    assert sum("restart 2 of 2" in line for line in lines) == 1
    assert lines[-1] == (
        "landmark_detector_node: error: the detector child exited with status 3 "
        "(no face mesh here), after 2 restart(s) (max_restarts)"
    )


@pytest.mark.parametrize("with_hri_msgs", [True, False])
def test_tracked_list_publisher_only_with_hri_msgs(
    ros_context, tmp_path, monkeypatch, with_hri_msgs
):
    assert importlib.util.find_spec("hri_msgs") is not None  # make venv builds it
    if not with_hri_msgs:
        monkeypatch.setattr(node_module, "IdsList", None)  # the import guard's other branch
    video = tmp_path / "clip.mp4"
    video.write_bytes(b"not read")
    node = node_module.LandmarkDetectorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("source", value=str(video)),
            Parameter("detector_python", value=str(_stand_in_child(tmp_path, "exec sleep 60"))),
        ],
    )
    try:
        assert (node.tracked_pub is not None) == with_hri_msgs
        assert node.count_publishers("/humans/faces/tracked") == int(with_hri_msgs)
    finally:
        node.destroy_node()
    assert node._child.poll() is not None  # the child is stopped with the node


@pytest.fixture(scope="module")
def astronaut_video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "astronaut.mp4"
    subprocess.run([str(DETECTOR_PYTHON), "-c", MAKE_VIDEO, str(path)], check=True, timeout=120)
    return path


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _bag(video, out):
    from face_filter.io.bag import iter_bag_messages

    result = subprocess.run(
        [sys.executable, "-m", "face_filter.cli", "detect", str(video), "--out", str(out)]
        + ["--fov", "60"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    return {
        topic: [m.data for m in iter_bag_messages(out, [topic])]
        for topic in (CAMERA_INFO, MEASURED, FLAT)
    }


@needs_detector
def test_file_source_publishes_what_detect_writes(astronaut_video, tmp_path, ros_context, launch):
    bag = _bag(astronaut_video, tmp_path / "bag")
    client = Node("detector_test_client", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(client)
    received: dict[str, list[bytes]] = {CAMERA_INFO: [], MEASURED: [], FLAT: []}
    for topic, kind in ((CAMERA_INFO, CameraInfo), (MEASURED, PointCloud2), (FLAT, PointCloud2)):
        client.create_subscription(
            kind, topic, lambda data, t=topic: received[t].append(bytes(data)), QOS, raw=True
        )
    proc = launch(
        NODE,
        *ros_args(
            source=str(astronaut_video),
            fov_deg=60.0,
            wait_for_subscribers=1,
            detector_python=str(DETECTOR_PYTHON),
        ),
    )
    n = FACE_FRAMES + BLANK_FRAMES
    spin_until(
        executor,
        lambda: proc.proc.poll() is not None and all(len(v) >= n for v in received.values()),
        timeout_s=300,
        what=f"{n} frames on every topic and the node's exit",
    )
    assert proc.proc.returncode == 0, proc.stderr()
    assert client.count_publishers("/humans/faces/tracked") == 0
    for topic in received:
        assert len(received[topic]) == len(bag[topic]) == n, topic
    live = [parse_pointcloud2(d) for d in received[MEASURED]]
    stored = [parse_pointcloud2(d) for d in bag[MEASURED]]
    stamps = np.array([_stamp(c) for c in live])
    # the container's times from the first frame, after the node clock at the first frame
    np.testing.assert_array_equal(stamps - stamps[0], [_stamp(c) for c in stored])
    np.testing.assert_allclose(np.diff(stamps), 1e9 / FPS, atol=1e3)
    assert stamps[0] > 1.5e18  # the node clock's time (after 2017), not from 0
    points = np.array([cloud_to_points(c) for c in live])
    np.testing.assert_array_equal(points, [cloud_to_points(c) for c in stored])  # bit for bit
    assert np.isfinite(points[:FACE_FRAMES]).all() and np.isnan(points[FACE_FRAMES:]).all()
    flat = [cloud_to_points(parse_pointcloud2(d), PIXEL_FIELDS) for d in received[FLAT]]
    stored_flat = [cloud_to_points(parse_pointcloud2(d), PIXEL_FIELDS) for d in bag[FLAT]]
    np.testing.assert_array_equal(flat, stored_flat)
    infos = [deserialize_message(d, CameraInfo) for d in received[CAMERA_INFO]]
    stored_info = deserialize_message(bag[CAMERA_INFO][0], CameraInfo)
    assert [_stamp(i) for i in infos] == list(stamps)
    assert list(infos[0].k) == list(stored_info.k) and infos[0].width == 512
    assert {c.header.frame_id for c in live} == {"camera_optical_frame"}


@needs_detector
def test_topic_source_skips_bad_images_and_lists_tracked_ids(ros_context, tmp_path):
    image_file = tmp_path / "astronaut.npy"
    subprocess.run(
        [
            str(DETECTOR_PYTHON),
            "-c",
            "import sys, numpy, skimage.data; numpy.save(sys.argv[1], skimage.data.astronaut())",
            str(image_file),
        ],
        check=True,
        timeout=120,
    )
    rgb = np.load(image_file)
    node = node_module.LandmarkDetectorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("source", value="topic"),
            Parameter("detector_python", value=str(DETECTOR_PYTHON)),
            # the two bad images are sent back to back: a queue shorter than the burst (sensor
            # data's 5 holds them, but the test must not depend on it) would keep only the last
            Parameter("image_qos_depth", value=10),
        ],
    )
    client = Node("detector_topic_client", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(client)
    tracked, measured = [], []
    client.create_subscription(IdsList, "/humans/faces/tracked", tracked.append, QOS)
    client.create_subscription(PointCloud2, MEASURED, measured.append, QOS)
    images = client.create_publisher(Image, "/camera/image_raw", QOS)
    try:
        spin_until(executor, lambda: images.get_subscription_count() >= 1, what="the node")

        def image(encoding, data, stamp_s, step=512 * 3):
            msg = Image(height=512, width=512, encoding=encoding, step=step, data=data)
            msg.header.stamp.sec = stamp_s
            return msg

        images.publish(image("yuv422", rgb.tobytes(), 1))
        images.publish(image("rgb8", rgb.tobytes()[:-1], 2))  # a byte short
        spin_until(executor, lambda: node.counts["bad_images"] == 2, what="two bad images")
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        stamp = 10
        while not measured:  # the first image may arrive before the child has started
            images.publish(image("bgr8", bgr.tobytes(), stamp))
            stamp += 1
            spin_until(executor, lambda: node.counts["frames"] >= stamp - 10, timeout_s=120)
        # every frame published so far (an image sent before the first cloud came back is one
        # more) arrives on both topics, in either order
        spin_until(
            executor,
            lambda: len(tracked) == len(measured) == node.counts["frames"],
            what="the tracked ids and clouds of every frame",
        )
        assert [list(t.ids) for t in tracked] == [["f00000"]] * len(tracked)
        assert [_stamp(t) for t in tracked] == [_stamp(m) for m in measured]
        assert _stamp(measured[0]) >= 10 * 10**9  # the image's stamp, not the clock's
        points = cloud_to_points(measured[0])
        assert np.isfinite(points).all() and 0.3 < np.median(points[:, 2]) < 1.2
        assert node.counts["bad_images"] == 2 and node._child.poll() is None  # still running
    finally:
        node.destroy_node()
        client.destroy_node()


@needs_detector
def test_topic_source_measures_with_the_cameras_camera_info(ros_context, tmp_path):
    """The camera's CameraInfo beside its images sets the intrinsics (depth ∝ f with the face-size
    prior, so doubling f doubles z); before it arrives f = image width; the node publishes no
    CameraInfo of its own and says its health on /diagnostics."""
    image_file = tmp_path / "astronaut.npy"
    subprocess.run(
        [
            str(DETECTOR_PYTHON),
            "-c",
            "import sys, numpy, skimage.data; numpy.save(sys.argv[1], skimage.data.astronaut())",
            str(image_file),
        ],
        check=True,
        timeout=120,
    )
    rgb = np.ascontiguousarray(np.load(image_file)[:320, 100:420])  # the face, 320 x 320
    node = node_module.LandmarkDetectorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("source", value="topic"),
            Parameter("detector_python", value=str(DETECTOR_PYTHON)),
            Parameter("static", value=True),  # the same answer for the same image
            Parameter("diagnostics_period_s", value=0.2),
        ],
    )
    client = Node("detector_camera_client", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(client)
    measured, diagnostics = [], []
    client.create_subscription(PointCloud2, MEASURED, measured.append, QOS)
    client.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    images = client.create_publisher(Image, "/camera/image_raw", QOS)
    infos = client.create_publisher(CameraInfo, CAMERA_INFO, QOS)
    info = CameraInfo(width=320, height=320, distortion_model="plumb_bob")
    info.k = [640.0, 0.0, 159.5, 0.0, 640.0, 159.5, 0.0, 0.0, 1.0]

    def depth_after(stamp: int, with_info: bool) -> float:
        before = node.counts["frames"]
        msg = Image(height=320, width=320, encoding="rgb8", step=960, data=rgb.tobytes())
        msg.header.stamp.sec = stamp
        if with_info:
            info.header.stamp.sec = stamp
            infos.publish(info)
            spin_until(executor, lambda: node._camera_intrinsics is not None, what="K")
        count = len(measured)
        images.publish(msg)
        spin_until(executor, lambda: len(measured) > count, timeout_s=120, what="a cloud")
        assert node.counts["frames"] == before + 1
        return float(np.median(cloud_to_points(measured[-1])[:, 2]))

    try:
        spin_until(executor, lambda: images.get_subscription_count() >= 1, what="the node")
        z_width = depth_after(1, with_info=False)
        assert node.intrinsics_source == "default f = image width (fallback)"
        z_camera = depth_after(2, with_info=True)
        assert node.intrinsics_source == "CameraInfo on /camera/camera_info"
        # the face's depth scales with f; its relief (mesh z, px) does not: a few 0.1 % apart
        assert z_camera / z_width == pytest.approx(640 / 320, rel=0.01)
        assert client.count_publishers(CAMERA_INFO) == 1  # the camera's only
        spin_until(executor, lambda: len(diagnostics) >= 2, what="/diagnostics")
        status = next(s for d in diagnostics for s in d.status if s.name.endswith("face mesh"))
        keys = {v.key for v in status.values}
        assert {"input_rate_hz", "output_rate_hz", "dropped_images", "detection_ms_mean"} <= keys
        assert {"faces_per_frame", "intrinsics"} <= keys
    finally:
        node.destroy_node()
        client.destroy_node()


def test_a_missing_or_disagreeing_camera_info_is_said_once(ros_context, tmp_path, monkeypatch):
    """The intrinsics' state (the camera's K, none yet, uncalibrated, the wrong size) is logged
    once per change, not per frame; the fallback is f = image width."""
    node = node_module.LandmarkDetectorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("source", value="topic"),
            Parameter("detector_python", value=str(_stand_in_child(tmp_path, "exec sleep 60"))),
        ],
    )
    said = []

    class Logger:
        def warning(self, text, **kwargs):
            said.append(("warning", text))

        def info(self, text, **kwargs):
            said.append(("info", text))

    monkeypatch.setattr(node, "get_logger", Logger)
    try:
        for _ in range(3):  # no CameraInfo yet
            assert node.intrinsics(320, 240).fx == 320.0
        uncalibrated = CameraInfo(width=320, height=240)  # K = 0
        for _ in range(3):
            node._on_camera_info(uncalibrated)
            assert node.intrinsics(320, 240).fx == 320.0
        info = CameraInfo(width=320, height=240)
        info.k = [500.0, 0.0, 160.0, 0.0, 500.0, 120.0, 0.0, 0.0, 1.0]
        for _ in range(3):
            node._on_camera_info(info)
            assert node.intrinsics(320, 240).fx == 500.0
        for _ in range(3):  # images of another size than the CameraInfo's
            assert node.intrinsics(640, 480).fx == 640.0
        other = CameraInfo(width=320, height=240)
        other.k = [400.0, 0.0, 160.0, 0.0, 400.0, 120.0, 0.0, 0.0, 1.0]
        node._on_camera_info(other)  # K changed: two publishers?
        assert node.intrinsics(320, 240).fx == 400.0
    finally:
        node.destroy_node()
    assert [level for level, _ in said] == [
        "warning",
        "warning",
        "info",
        "warning",
        "warning",
        "info",
    ]
    assert "no CameraInfo on /camera/camera_info yet" in said[0][1]
    assert "uncalibrated" in said[1][1]
    assert "fx 500.0" in said[2][1]
    assert "is for 320x240" in said[3][1] and "640x480" in said[3][1]
    assert "changed" in said[4][1] and "fx 400.0" in said[4][1]  # then K from it again
