"""detector.step.DetectionStep: landmark_detector_node's per-frame logic without rclpy: ids by
association, the layout measured, each open face's two clouds (NaN when unseen), the tracked
list, the CameraInfo when asked, as the bytes the detect command's writers give."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, PointCloud2

from face_filter.core.layouts import UPNA54
from face_filter.detector.command import camera_info_cdr, pixels_cdr
from face_filter.detector.geometry import Intrinsics, measure
from face_filter.detector.step import CAMERA_INFO, DetectionStep
from face_filter.io.pointcloud import landmarks_to_cloud

CAMERA = Intrinsics.default(640, 480)
NS = "/humans/faces"
NO_FACE = np.empty((0, 478, 3))  # a frame without faces, as the child's record holds it


def mesh(x_px: float, seed: int) -> np.ndarray:
    """A face mesh centred at ``x_px`` with its eyes 63 px apart."""
    points = np.random.default_rng(seed).normal(0.0, 20.0, (478, 3)) + [x_px, 240.0, 0.0]
    points[468, :2], points[473, :2] = (x_px - 31.5, 230.0), (x_px + 31.5, 230.0)
    return points


def test_a_frame_gives_each_open_face_s_clouds_then_the_tracked_list():
    step = DetectionStep(UPNA54, 1.0, 2, 0.063, NS, "cam", camera_info=True)
    first = step.process(np.stack([mesh(150.0, 0), mesh(450.0, 1)]), CAMERA, 5_000_000_000)
    assert first.open_ids == ("f00000", "f00001")
    topics = [o.topic for o in first.outputs]
    assert topics == [
        CAMERA_INFO,
        f"{NS}/f00000/landmarks/measured",
        f"{NS}/f00000/landmarks/measured_2d",
        f"{NS}/f00001/landmarks/measured",
        f"{NS}/f00001/landmarks/measured_2d",
        f"{NS}/tracked",
    ]
    assert all(o.stamp_ns == 5_000_000_000 for o in first.outputs)
    info = deserialize_message(first.outputs[0].payload, CameraInfo)
    assert info == deserialize_message(camera_info_cdr(CAMERA, 5_000_000_000, "cam"), CameraInfo)
    metres, pixels = measure(np.stack([mesh(150.0, 0), mesh(450.0, 1)]), UPNA54, CAMERA, 0.063)
    got = deserialize_message(first.outputs[3].payload, PointCloud2)
    assert got == landmarks_to_cloud(metres[1], 5_000_000_000, "cam")
    flat = deserialize_message(first.outputs[4].payload, PointCloud2)
    assert flat == deserialize_message(pixels_cdr(pixels[1], 5_000_000_000, "cam"), PointCloud2)
    # the right face alone in the next frame: the left one stays open, all NaN
    second = step.process(mesh(452.0, 2)[None], CAMERA, 5_033_333_333)
    assert second.open_ids == ("f00000", "f00001")
    left = deserialize_message(second.outputs[1].payload, PointCloud2)
    assert len(left.data) == 54 * 12 and np.isnan(np.frombuffer(left.data, "<f4")).all()


def test_the_tracked_list_is_an_ids_list_of_the_open_faces():
    hri_msgs = pytest.importorskip("hri_msgs.msg")
    step = DetectionStep(UPNA54, 1.0, 1, 0.063, NS, "cam")
    step.process(mesh(150.0, 0)[None], CAMERA, 10)
    result = step.process(NO_FACE, CAMERA, 20)
    assert result.open_ids == ("f00000",)  # seen 1 frame ago: max_missed 1 keeps it
    tracked = deserialize_message(result.outputs[-1].payload, hri_msgs.IdsList)
    assert tracked.ids == ["f00000"] and tracked.header.stamp.nanosec == 20
    assert [o.topic for o in step.process(NO_FACE, CAMERA, 30).outputs] == [f"{NS}/tracked"]
    step.reset()
    assert step.process(mesh(150.0, 0)[None], CAMERA, 40).open_ids == ("f00001",)
