"""A video played as a ROS camera, and what came back on /tf: the harness of the camera → /tf
chain (test/system/test_camera_to_tf.py, bench/real_video/camera_to_tf.py).

:class:`CameraPlayer` publishes frames as a camera driver does: ``<ns>/image_raw``
(sensor_msgs/Image rgb8) and ``<ns>/camera_info`` (the given K) with one stamp per frame, at
``fps``, reliable or best effort. Until the chain answers (a first /tf) it repeats the first frame
(warm-up, not counted: the face mesh's start-up takes seconds); then it plays every frame once.
It records, per counted frame, the wall time it was published, and per /tf transform of the
face's frame the wall time it arrived, its translation and rotation, so that

- frames posed = counted frames whose stamp came back on /tf;
- latency = /tf arrival − image publication, in frames (× fps), per posed frame;

and keeps the measured_2d clouds (the chain's landmarks, to pose them again offline with the true
intrinsics) and the detector's /diagnostics statuses. :func:`read_video` decodes a file with PyAV
(in the main environment).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from tf2_msgs.msg import TFMessage

NS_PER_S = 1_000_000_000


def read_video(path: Path, max_frames: int | None = None) -> tuple[list[np.ndarray], float]:
    """The RGB frames (H, W, 3) uint8 of a video file and its frame rate (PyAV)."""
    import av

    frames = []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        fps = float(stream.average_rate)
        for frame in container.decode(stream):
            frames.append(frame.to_ndarray(format="rgb24"))
            if max_frames is not None and len(frames) >= max_frames:
                break
    return frames, fps


def camera_info(width: int, height: int, k: Sequence[float], frame_id: str) -> CameraInfo:
    """A CameraInfo of pinhole K = (fx, fy, cx, cy), no distortion."""
    fx, fy, cx, cy = (float(v) for v in k)
    msg = CameraInfo(width=width, height=height, distortion_model="plumb_bob")
    msg.header.frame_id = frame_id
    msg.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    msg.d = [0.0] * 5
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


@dataclass
class Posed:
    """One /tf answer: arrival (wall ns), translation (m), quaternion (x, y, z, w)."""

    arrival_ns: int
    translation: np.ndarray
    quat_xyzw: np.ndarray


@dataclass
class PlayResult:
    """What one play recorded (module docstring)."""

    fps: float
    published_ns: dict[int, int] = field(default_factory=dict)  # stamp → wall ns
    posed: dict[int, Posed] = field(default_factory=dict)  # stamp → answer
    clouds: list[bytes] = field(default_factory=list)  # measured_2d, every frame
    cloud_arrival_ns: list[int] = field(default_factory=list)  # when each came (wall ns)
    diagnostics: list[dict[str, str]] = field(default_factory=list)  # the detector's
    warmup_frames: int = 0  # first-frame repeats before the chain answered
    pose_diagnostics: list[dict[str, str]] = field(default_factory=list)  # head_pose_node's

    @property
    def posed_fraction(self) -> float:
        counted = set(self.published_ns)
        return len(counted & set(self.posed)) / max(len(counted), 1)

    def latency_frames(self) -> np.ndarray:
        """(/tf arrival − publication) × fps of each posed counted frame."""
        return np.array(
            [
                (self.posed[s].arrival_ns - t) * self.fps / NS_PER_S
                for s, t in sorted(self.published_ns.items())
                if s in self.posed
            ]
        )


class CameraPlayer(Node):
    """The camera of the module docstring; :meth:`play` runs it on an executor."""

    def __init__(
        self,
        frames: Sequence[np.ndarray],
        fps: float,
        k: Sequence[float],
        reliability: str = "best_effort",
        namespace: str = "/camera",
        frame_id: str = "camera_optical_frame",
        face_frame: str = "face_f00000",
        clouds_topic: str = "/humans/faces/f00000/landmarks/measured_2d",
        **node_kwargs,
    ) -> None:
        super().__init__("camera_player", **node_kwargs)
        self.frames, self.fps, self.frame_id, self.face_frame = frames, fps, frame_id, face_frame
        height, width = frames[0].shape[:2]
        self.info = camera_info(width, height, k, frame_id)
        policy = {
            "best_effort": ReliabilityPolicy.BEST_EFFORT,
            "reliable": ReliabilityPolicy.RELIABLE,
        }[reliability]
        qos = QoSProfile(depth=1, reliability=policy)
        self.image_pub = self.create_publisher(Image, f"{namespace}/image_raw", qos)
        self.info_pub = self.create_publisher(CameraInfo, f"{namespace}/camera_info", qos)
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(TFMessage, "/tf", self._on_tf, deep)
        self.create_subscription(PointCloud2, clouds_topic, self._on_cloud, deep, raw=True)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 100)
        self.result = PlayResult(fps)

    def _on_tf(self, msg: TFMessage) -> None:
        now = time.monotonic_ns()
        for t in msg.transforms:
            if t.child_frame_id != self.face_frame:
                continue
            stamp = t.header.stamp.sec * NS_PER_S + t.header.stamp.nanosec
            tr, q = t.transform.translation, t.transform.rotation
            self.result.posed.setdefault(
                stamp, Posed(now, np.array([tr.x, tr.y, tr.z]), np.array([q.x, q.y, q.z, q.w]))
            )

    def _on_cloud(self, data: bytes) -> None:
        self.result.cloud_arrival_ns.append(time.monotonic_ns())
        self.result.clouds.append(bytes(data))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.endswith("face mesh"):
                self.result.diagnostics.append(values)
            elif status.name.endswith("head pose filter"):
                self.result.pose_diagnostics.append(values)

    def _publish(self, index: int, stamp_ns: int) -> None:
        frame = self.frames[index]
        height, width = frame.shape[:2]
        image = Image(height=height, width=width, encoding="rgb8", step=width * 3)
        image.data = frame.tobytes()
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        for msg in (image, self.info):
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            msg.header.frame_id = self.frame_id
        self.info_pub.publish(self.info)
        self.image_pub.publish(image)

    def play(self, executor, warmup_timeout_s: float = 120.0, tail_s: float = 2.0) -> PlayResult:
        """Warm up (first frame until a /tf), play every frame at ``fps``, wait ``tail_s`` for the
        last answers; RuntimeError if the chain never answers."""
        period_ns = int(round(NS_PER_S / self.fps))
        stamp_ns = self.get_clock().now().nanoseconds
        deadline = time.monotonic() + warmup_timeout_s
        while not self.result.posed:
            if time.monotonic() > deadline:
                raise RuntimeError(f"no /tf for {self.face_frame} in {warmup_timeout_s} s")
            self._publish(0, stamp_ns)
            self.result.warmup_frames += 1
            stamp_ns += period_ns
            executor.spin_once(timeout_sec=period_ns / NS_PER_S)
        start = time.monotonic_ns()
        for index in range(len(self.frames)):
            due = start + index * period_ns
            while (wait := due - time.monotonic_ns()) > 0:
                executor.spin_once(timeout_sec=wait / NS_PER_S)
            self.result.published_ns[stamp_ns] = time.monotonic_ns()
            self._publish(index, stamp_ns)
            stamp_ns += period_ns
        end = time.monotonic() + tail_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        return self.result


def reference_poses(clouds: Sequence[bytes], k: Sequence[float], values: dict) -> dict[int, Posed]:
    """The face frame's /tf transform per stamp when head_pose_node's step poses the chain's
    measured_2d clouds with the intrinsics ``k`` (fx, fy, cx, cy) given explicitly."""
    from rclpy.serialization import deserialize_message
    from tf2_msgs.msg import TFMessage

    from face_filter.io.pointcloud_cdr import parse_pointcloud2
    from face_filter.pipeline.head_pose import (
        TF_TOPIC,
        HeadPoseStep,
        head_pose_settings,
        load_camera,
        load_face_model,
    )

    fx, fy, cx, cy = (float(v) for v in k)
    explicit = {"camera.fx": fx, "camera.fy": fy, "camera.cx": cx, "camera.cy": cy}
    settings = head_pose_settings({**values, "model": "rigid_head_2d", **explicit})

    step = HeadPoseStep(
        settings, load_face_model(settings), load_camera(settings), face_id="f00000"
    )
    poses = {}
    for data in clouds:
        frames = step.process(parse_pointcloud2(data), {TF_TOPIC}).payload(TF_TOPIC)
        if frames is None:
            continue
        t = deserialize_message(frames, TFMessage).transforms[0]
        stamp = t.header.stamp.sec * NS_PER_S + t.header.stamp.nanosec
        tr, q = t.transform.translation, t.transform.rotation
        poses[stamp] = Posed(0, np.array([tr.x, tr.y, tr.z]), np.array([q.x, q.y, q.z, q.w]))
    return poses


def pose_errors(
    posed: dict[int, Posed], reference: dict[int, Posed]
) -> tuple[np.ndarray, np.ndarray]:
    """Per common stamp: position error (mm) and rotation angle error (deg), 2·acos|q·q_ref|."""
    stamps = sorted(set(posed) & set(reference))
    position_mm = np.array(
        [1e3 * np.linalg.norm(posed[s].translation - reference[s].translation) for s in stamps]
    )
    dots = np.array([abs(float(posed[s].quat_xyzw @ reference[s].quat_xyzw)) for s in stamps])
    angle_deg = np.degrees(2 * np.arccos(np.clip(dots, 0.0, 1.0)))
    return position_mm, angle_deg
