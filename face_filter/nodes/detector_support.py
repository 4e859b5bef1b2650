"""What ``landmark_detector_node`` needs beside rclpy: the camera's topic names, its CameraInfo as
intrinsics, the newest-frame handoff to the face-mesh child, the health counts of /diagnostics and
the sorting of the child's stderr.

- :func:`image_to_rgb`: a sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8) as RGB.
- :func:`camera_info_topic_of`: image_transport's convention (``getCameraInfoTopic``): a camera's
  ``camera_info`` is the sibling of its image topic, ``/ns/image_raw`` → ``/ns/camera_info``.
- :class:`LatestFrame`: a one-slot mailbox. The subscription puts each image, replacing one the
  child has not taken yet (that one is dropped and counted); the writer thread takes the newest
  once the child has answered the previous one. So at most one image waits and one is in the face
  mesh: an image is answered at most two face-mesh times after it arrives, whatever the camera's
  rate, and a slow face mesh drops frames instead of building a backlog.
- :class:`DetectorHealth`: the counts of one /diagnostics window and since start.
- :func:`child_log_level`: MediaPipe's and TensorFlow Lite's start-up chatter on stderr (``INFO:
  Created TensorFlow Lite XNNPACK delegate``, absl's ``WARNING: All log messages before
  absl::InitializeLog()``, glog ``I…``/``W…`` lines) is DEBUG; glog ``E``/``F`` lines and
  everything else (the child's own messages, a traceback) stay visible.
"""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from face_filter.detector.geometry import Intrinsics, valid_k
from face_filter.io.diagnostics_cdr import OK, Status

WARN = 1  # diagnostic_msgs/DiagnosticStatus.WARN
CAMERA_INFO = "camera_info"
_GLOG = re.compile(r"^([IWEF])\d{4} \d\d:\d\d:\d\d")
ENCODINGS = {"rgb8": (3, None), "bgr8": (3, [2, 1, 0]), "rgba8": (4, None)}
ENCODINGS.update({"bgra8": (4, [2, 1, 0]), "mono8": (1, None)})
_CHATTER = ("INFO: ", "WARNING: All log messages before absl::InitializeLog()")


def camera_info_topic_of(image_topic: str) -> str:
    """The CameraInfo topic beside ``image_topic`` (image_transport's ``getCameraInfoTopic``).

    >>> camera_info_topic_of("/camera/image_raw"), camera_info_topic_of("image")
    ('/camera/camera_info', 'camera_info')
    """
    head, slash, _ = image_topic.rstrip("/").rpartition("/")
    return f"{head}{slash}{CAMERA_INFO}"


def intrinsics_of_camera_info(msg, topic: str) -> Intrinsics | None:
    """The :class:`Intrinsics` of a sensor_msgs/CameraInfo (K, D, image size); None when K or the
    size is unset (an uncalibrated driver's CameraInfo)."""
    k = np.asarray(msg.k, dtype=float)
    width, height = int(msg.width), int(msg.height)
    if not valid_k(k) or width <= 0 or height <= 0:
        return None
    return Intrinsics.from_k(
        width,
        height,
        k,
        str(msg.distortion_model or "plumb_bob"),
        tuple(float(c) for c in msg.d),
        f"CameraInfo on {topic}",
    )


def describe(intrinsics: Intrinsics) -> str:
    """``fx 320.0 fy 320.0 c (159.5, 159.5) px, 320x320`` (the log lines')."""
    i = intrinsics
    return f"fx {i.fx:.1f} fy {i.fy:.1f} c ({i.cx:.1f}, {i.cy:.1f}) px, {i.width}x{i.height}"


def image_to_rgb(msg) -> np.ndarray:
    """The (H, W, 3) uint8 RGB image of a sensor_msgs/Image (module docstring's encodings);
    ValueError naming what is wrong."""
    if msg.encoding not in ENCODINGS:
        raise ValueError(f"encoding {msg.encoding!r} is not one of {', '.join(ENCODINGS)}")
    channels, order = ENCODINGS[msg.encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if not (0 < height < 65536 and 0 < width < 65536):
        raise ValueError(f"image size {width}x{height} out of range")
    data = np.frombuffer(bytes(msg.data), np.uint8)
    if step < width * channels or data.size < step * height:
        raise ValueError(
            f"{width}x{height} {msg.encoding} needs step >= {width * channels} and "
            f"{step * height} bytes, got step {step} and {data.size} bytes"
        )
    pixels = data[: step * height].reshape(height, step)[:, : width * channels]
    pixels = pixels.reshape(height, width, channels)
    if channels == 1:
        return np.repeat(pixels, 3, axis=2)
    rgb = pixels[:, :, order] if order is not None else pixels[:, :, :3]
    return np.ascontiguousarray(rgb)


class LatestFrame:
    """A one-slot mailbox with flow control (module docstring). Thread-safe."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: object | None = None
        self._busy = False
        self._closed = False

    def put(self, item: object) -> bool:
        """Offer the newest frame; True when it replaced a frame that was never sent (a drop)."""
        with self._cond:
            replaced = self._item is not None
            self._item = item
            self._cond.notify_all()
            return replaced

    def take(self, timeout_s: float) -> object | None:
        """The newest frame once the child is idle (it then counts as busy), else None after
        ``timeout_s`` or when closed."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._closed is False and (self._item is None or self._busy):
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            if self._closed:
                return None
            item, self._item, self._busy = self._item, None, True
            return item

    def answered(self) -> None:
        """The child answered the frame it was sent: it may take the next one."""
        with self._cond:
            self._busy = False
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


@dataclass
class HealthWindow:
    """One /diagnostics window's counts."""

    started_s: float = field(default_factory=time.monotonic)
    images: int = 0
    frames: int = 0
    dropped: int = 0
    faces: int = 0
    detection_ms: list[float] = field(default_factory=list)


class DetectorHealth:
    """The detector's counts: a window (rates, drops, face-mesh time, faces) and totals.
    Thread-safe (images arrive on the executor, frames on the reader thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.window = HealthWindow()
        self.totals = {"images": 0, "frames": 0, "dropped_images": 0}

    def image(self, dropped: bool) -> None:
        with self._lock:
            self.window.images += 1
            self.totals["images"] += 1
            if dropped:
                self.window.dropped += 1
                self.totals["dropped_images"] += 1

    def frame(self, faces: int, detection_ms: float) -> None:
        with self._lock:
            self.window.frames += 1
            self.window.faces += faces
            self.window.detection_ms.append(float(detection_ms))
            self.totals["frames"] += 1

    def status(self, name: str, counts: dict[str, int], extra: dict[str, str]) -> Status:
        """The window's DiagnosticStatus (WARN when frames were dropped); starts a new window."""
        with self._lock:
            window, self.window = self.window, HealthWindow()
            totals = dict(self.totals)
        elapsed = max(time.monotonic() - window.started_s, 1e-9)
        times = np.asarray(window.detection_ms)
        values = {
            "window_s": f"{elapsed:.3f}",
            "input_rate_hz": f"{window.images / elapsed:.3f}",
            "output_rate_hz": f"{window.frames / elapsed:.3f}",
            "dropped_in_window": str(window.dropped),
            "dropped_images": str(totals["dropped_images"]),
            "images": str(totals["images"]),
            "frames": str(totals["frames"]),
            "detection_ms_mean": f"{times.mean():.2f}" if times.size else "nan",
            "detection_ms_max": f"{times.max():.2f}" if times.size else "nan",
            "faces_per_frame": f"{window.faces / window.frames:.3f}" if window.frames else "nan",
            **{key: str(value) for key, value in counts.items()},
            **extra,
        }
        if window.dropped:
            level = WARN
            message = (
                f"{window.dropped} of {window.images} images dropped in {elapsed:.1f} s: the face "
                "mesh is slower than the camera (the newest frame wins)"
            )
        else:
            level, message = OK, "ok"
        return Status(level, name, message, "face_filter", tuple(values.items()))


def child_log_level(line: str) -> str:
    """``debug`` for the face mesh's chatter, ``error`` for glog E/F lines, else ``warning``."""
    glog = _GLOG.match(line)
    if glog:
        return "debug" if glog.group(1) in "IW" else "error"
    if line.startswith(_CHATTER):
        return "debug"
    return "warning"
