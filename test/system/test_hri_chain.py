"""head_pose_node as its own process beside a hri_face_detect double, started the way the README's
HRI section says (``hri.input``, ``hri.frame_prefix:=filtered_``, ``camera.info_topic`` the
camera's): the filtered frames of two faces (70 points and YuNet's five) reach a libhri-style /tf
reader next to the detector's own names, and the faces' topics vanish when the tracked list
empties."""

from __future__ import annotations

import numpy as np
from hri_double import (
    CAMERA_FRAME,
    FRAME_NS,
    T0_NS,
    YUNET_POINTS,
    Detector,
    SyntheticFace,
    TfConsumer,
    axes_error_deg,
    camera_info,
)
from rclpy.executors import SingleThreadedExecutor
from ros_env import spin_until

FRAMES = 40
SETTLE = 15


def test_subprocess_node_tracks_hri_faces_under_a_prefix(ros_context, launch):
    launch(
        "head_pose_node",
        "--ros-args",
        "-p",
        "model:=rigid_head_2d",
        "-p",
        "hri.input:=true",
        "-p",
        "hri.frame_prefix:=filtered_",
        "-p",
        "camera.info_topic:=/camera/color/camera_info",
    )
    detector = Detector(ros_context)
    info_pub = detector.create_publisher(type(camera_info()), "/camera/color/camera_info", 10)
    consumer = TfConsumer(ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(detector)
    executor.add_node(consumer)
    spin_until(
        executor,
        lambda: (
            info_pub.get_subscription_count() >= 1
            and detector.tracked_pub.get_subscription_count() >= 1
            and consumer.count_publishers("/tf") >= 1
        ),
        timeout_s=60.0,
        what="head_pose_node up",
    )
    info_pub.publish(camera_info())
    faces = [
        SyntheticFace.from_database("a", 1, 7),
        SyntheticFace.from_database("b", 2, 8, YUNET_POINTS),
    ]
    detector.publish_frame(faces, 0, T0_NS)
    spin_until(
        executor,
        lambda: all(p.get_subscription_count() >= 1 for p in detector.landmark_pubs.values()),
        timeout_s=30.0,
        what="landmarks subscribed",
    )
    for k in range(FRAMES):
        stamp = T0_NS + k * FRAME_NS
        detector.publish_frame(faces, k, stamp)
        spin_until(
            executor,
            lambda stamp=stamp: all(
                (f"filtered_gaze_{f.face_id}", stamp) in consumer.transforms for f in faces
            ),
            timeout_s=30.0,
            what=f"/tf of frame {k}",
        )
    assert not any(child.startswith("face_") for child, _ in consumer.transforms)
    for face in faces:
        for k in range(SETTLE, FRAMES):
            o, R = consumer.lookup(
                CAMERA_FRAME, f"filtered_face_{face.face_id}", T0_NS + k * FRAME_NS
            )
            true_origin, true_axes = face.truth(k)
            assert axes_error_deg(R, true_axes) < 2.0, (face.face_id, k)
            assert 1000.0 * np.linalg.norm(o - true_origin) < 10.0, (face.face_id, k)
    assert consumer.count_publishers("/humans/faces/a/landmarks_filtered") == 1
    detector.publish_frame([], FRAMES, T0_NS + FRAMES * FRAME_NS)
    spin_until(
        executor,
        lambda: (
            consumer.count_publishers("/humans/faces/a/head_pose") == 0
            and consumer.count_publishers("/humans/faces/b/landmarks_filtered") == 0
        ),
        timeout_s=30.0,
        what="the faces' topics gone",
    )
    executor.shutdown()
