"""landmark_detector_node's helpers: the camera's topic names and CameraInfo, the newest-frame
handoff, the /diagnostics counts and the sorting of MediaPipe's stderr."""

from __future__ import annotations

import threading

import pytest
from sensor_msgs.msg import CameraInfo

from face_filter.io.diagnostics_cdr import OK
from face_filter.nodes.detector_support import (
    WARN,
    DetectorHealth,
    LatestFrame,
    camera_info_topic_of,
    child_log_level,
    intrinsics_of_camera_info,
)


@pytest.mark.parametrize(
    ("image", "info"),
    [
        ("/camera/image_raw", "/camera/camera_info"),
        ("/robot/head/color/image_raw", "/robot/head/color/camera_info"),
        ("image", "camera_info"),
        ("cam/image_rect/", "cam/camera_info"),
        ("/image", "/camera_info"),
    ],
)
def test_camera_info_is_the_sibling_of_the_image_topic(image, info):
    assert camera_info_topic_of(image) == info


def test_camera_info_gives_its_k_and_none_when_uncalibrated():
    msg = CameraInfo(width=320, height=240, distortion_model="plumb_bob")
    msg.k = [300.0, 0.0, 161.0, 0.0, 302.0, 119.0, 0.0, 0.0, 1.0]
    msg.d = [0.1, 0.0, 0.0, 0.0, 0.0]
    camera = intrinsics_of_camera_info(msg, "/cam/camera_info")
    assert (camera.fx, camera.fy, camera.cx, camera.cy) == (300.0, 302.0, 161.0, 119.0)
    assert (camera.width, camera.height, camera.distortion[0]) == (320, 240, 0.1)
    assert camera.source == "CameraInfo on /cam/camera_info"
    assert intrinsics_of_camera_info(CameraInfo(width=320, height=240), "x") is None  # K = 0
    msg.width = 0
    assert intrinsics_of_camera_info(msg, "x") is None


def test_latest_frame_keeps_the_newest_and_waits_for_the_answer():
    slot = LatestFrame()
    assert slot.put("a") is False
    assert slot.put("b") is True  # "a" was never sent: dropped
    assert slot.take(0.01) == "b"
    assert slot.put("c") is False
    assert slot.take(0.05) is None  # the child has not answered "b" yet
    assert slot.put("d") is True
    slot.answered()
    assert slot.take(0.01) == "d"
    taken = []
    waiter = threading.Thread(target=lambda: taken.append(slot.take(5.0)))
    waiter.start()
    slot.put("e")
    slot.answered()  # the take that waited gets "e" as soon as the child is idle
    waiter.join(5.0)
    assert taken == ["e"]
    slot.close()
    assert slot.closed and slot.take(0.01) is None


def test_health_window_counts_drops_and_warns():
    health = DetectorHealth()
    for dropped in (False, True, False, True):
        health.image(dropped)
    health.frame(1, 20.0)
    health.frame(2, 40.0)
    status = health.status("/det: face mesh", {"bad_images": 3}, {"intrinsics": "K"})
    values = dict(status.values)
    assert status.level == WARN and "2 of 4 images dropped" in status.message
    assert values["dropped_in_window"] == values["dropped_images"] == "2"
    assert values["detection_ms_mean"] == "30.00" and values["detection_ms_max"] == "40.00"
    assert values["faces_per_frame"] == "1.500" and values["bad_images"] == "3"
    assert values["intrinsics"] == "K" and values["frames"] == "2" and values["images"] == "4"
    status = health.status("/det: face mesh", {}, {})  # a new window: nothing happened in it
    values = dict(status.values)
    assert status.level == OK and values["dropped_in_window"] == "0"
    assert values["dropped_images"] == "2" and values["detection_ms_mean"] == "nan"


@pytest.mark.parametrize(
    ("line", "level"),
    [
        ("INFO: Created TensorFlow Lite XNNPACK delegate for CPU.", "debug"),
        (
            "WARNING: All log messages before absl::InitializeLog() is called are written to "
            "STDERR",
            "debug",
        ),
        (
            "W0000 00:00:1798055258.450105   11719 inference_feedback_manager.cc:114] Feedback "
            "manager requires a model with a single signature inference.",
            "debug",
        ),
        ("I0000 00:00:1798055258.4 11719 gl_context.cc:357] GL version: 3.2", "debug"),
        ("E0000 00:00:1798055258.4 11719 calculator_graph.cc:887] INTERNAL: failed", "error"),
        ("F0000 00:00:1798055258.4 11719 x.cc:1] Check failed", "error"),
        ("face_filter.detector.live: frame 3: bad image", "warning"),
        ("Traceback (most recent call last):", "warning"),
    ],
)
def test_mediapipe_chatter_is_debug_and_errors_stay_visible(line, level):
    assert child_log_level(line) == level
