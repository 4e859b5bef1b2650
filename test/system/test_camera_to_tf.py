"""From a camera to /tf, as the README's "From a camera to /tf" section starts it: a video played
as a best-effort camera (``<ns>/image_raw`` + ``<ns>/camera_info``, the true intrinsics) through
landmark_detector_node (``source:=topic``, nothing else about the camera) and head_pose_node
(``rigid_head_2d``, ``face_id_source:=namespace``, the real-face values). The chain must use the
camera's intrinsics by default: its /tf poses are compared with the same landmarks posed offline
with the true intrinsics given explicitly, and with the synthetic fallback camera (which must be
far off, or the comparison could not fail). Then Ctrl-C stops the detector quietly: its stderr
holds its one start-up line and none of MediaPipe's chatter.

The video: scikit-image's astronaut photograph (its face, 320 × 320: 307 kB a frame, under Fast
DDS's 512 kB shared-memory segment, see the README) under smooth perspective warps, made in the
detector environment; skipped without it.
"""

from __future__ import annotations

import signal
import subprocess
import textwrap

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from ros_env import ros_args
from test_landmark_detector_node import DETECTOR_PYTHON, needs_detector

from face_filter.pipeline.profiles import profile_values
from face_filter.tools.camera_player import CameraPlayer, pose_errors, reference_poses

FRAMES = 60
# the face mesh takes 20-80 ms a frame here under load (docs/results/REAL_VIDEO.md): at 5 fps it
# keeps up, so every frame can be posed (the camera's own rates: bench/real_video/camera_to_tf.py)
FPS = 5.0
SIZE = 320
TRUE_K = (300.0, 300.0, 161.0, 158.0)  # fx, fy, cx, cy: not the f = width fallback
FALLBACK_K = (1010.0, 1010.0, 640.0, 360.0)  # the synthetic database's camera
MAKE_FRAMES = textwrap.dedent(
    """
    import sys, cv2, numpy as np, skimage.data
    face = np.ascontiguousarray(skimage.data.astronaut()[:{size}, 100:100 + {size}])
    s = {size} - 1.0
    corners = np.float32([[0, 0], [s, 0], [s, s], [0, s]])
    frames = []
    for t in range({frames}):
        a = 2 * np.pi * t / {frames}
        d = 18 * np.float32([[np.sin(a), 0], [-np.sin(a), 0.5 * np.cos(a)],
                             [-np.sin(a), 0], [np.sin(a), -0.5 * np.cos(a)]])
        m = cv2.getPerspectiveTransform(corners, corners + d)
        frames.append(cv2.warpPerspective(face, m, ({size}, {size}), flags=cv2.INTER_LINEAR))
    np.save(sys.argv[1], np.stack(frames))
    """
).format(size=SIZE, frames=FRAMES)


def head_pose_values() -> dict:
    return {"model": "rigid_head_2d", **profile_values("real_faces", "head_pose")}


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "astronaut_warped.npy"
    subprocess.run([str(DETECTOR_PYTHON), "-c", MAKE_FRAMES, str(path)], check=True, timeout=120)
    return list(np.load(path))


@needs_detector
def test_a_camera_to_tf_uses_the_cameras_intrinsics(frames, ros_context, launch):
    detector = launch(
        "landmark_detector_node",
        *ros_args(source="topic", detector_python=str(DETECTOR_PYTHON)),
    )
    pose = launch(
        "head_pose_node",
        *ros_args(
            face_id_source="namespace",
            **{k.replace(".", "__"): v for k, v in head_pose_values().items()},
        ),
    )
    player = CameraPlayer(frames, FPS, TRUE_K, "best_effort", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(player)
    try:
        result = player.play(executor)
        # one source of the tracked list and of the camera's intrinsics in this variant
        assert player.count_publishers("/humans/faces/tracked") == 1
        assert player.count_publishers("/camera/camera_info") == 1
    finally:
        executor.shutdown()
        player.destroy_node()
    assert detector.proc.poll() is None and pose.proc.poll() is None
    detector.send_signal(signal.SIGINT)  # Ctrl-C: a quiet stop
    assert detector.wait(30) == 0
    lines = detector.stderr().splitlines()
    assert sum("reads /camera/image_raw" in line for line in lines) == 1, lines  # start-up
    chatter = ("not published", "XNNPACK", "absl::InitializeLog", "W0000")
    assert not [line for line in lines if any(c in line for c in chatter)], lines
    # a frame not posed: dropped by the detector (load; see dropped_images), or no face found
    missing = [i for i, s in enumerate(sorted(result.published_ns)) if s not in result.posed]
    health = result.diagnostics[-1] if result.diagnostics else {}
    assert result.posed_fraction >= 0.98, (missing, health.get("dropped_images"))
    counted = {s: result.posed[s] for s in result.published_ns if s in result.posed}
    position_mm, angle_deg = pose_errors(
        counted, reference_poses(result.clouds, TRUE_K, head_pose_values())
    )
    assert len(position_mm) == len(counted)
    # online == offline on the same landmarks: the live filter may have restarted once when
    # the camera's CameraInfo replaced the fallback during the warm-up, and has converged since
    assert position_mm.max() < 20.0 and angle_deg.max() < 3.0, (position_mm.max(), angle_deg.max())
    wrong_mm, _ = pose_errors(
        counted, reference_poses(result.clouds, FALLBACK_K, head_pose_values())
    )
    assert np.median(wrong_mm) > 100.0  # the comparison tells the cameras apart
    depth = np.median([p.translation[2] for p in counted.values()])
    assert 0.2 < depth < 1.5  # a face in front of the camera
    assert result.diagnostics and result.diagnostics[-1]["intrinsics"] == (
        "CameraInfo on /camera/camera_info"
    )
