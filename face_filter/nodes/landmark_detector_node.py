"""The landmark detector node: MediaPipe's face mesh live, publishing what ``face-filter detect``
writes into its bags.

Source (``source``): a video file (its frames at the container's rate × ``rate_scale``), an OpenCV
camera ``camera:N``, or ``topic`` (``sensor_msgs/Image`` on ``image_topic``; encodings rgb8,
bgr8, rgba8, bgra8, mono8). For each frame it publishes, stamped with the frame's time (file and
camera: the node clock at the first frame plus the frame's time from the first; topic: the
image's own stamp):

- ``/camera/camera_info`` (``camera_info_topic``): sensor_msgs/CameraInfo, the intrinsics used;
- for every open face id ``<id>`` (``face_filter.detector.association``: ids ``f00000``, … by
  nearest centroid within ``gate`` × the face's size, closed after ``max_missed`` frames unseen),
  ``<faces_namespace>/<id>/landmarks/measured`` (PointCloud2 FLOAT32 x, y, z, metres, optical
  frame ``frame_id``; all-NaN in a frame where the open face was not seen) and
  ``.../landmarks/measured_2d`` (FLOAT32 u, v, pixels), the ``layout``'s points measured by
  ``face_filter.detector.geometry.measure`` (face-size depth prior ``ipd_m``; intrinsics from
  ``camera_info_file``, ``fov_deg`` or f = image width);
- ``<faces_namespace>/tracked`` (hri_msgs/IdsList: the open ids) when ``hri_msgs`` imports.

The messages are the bytes the bag writer writes (the same functions of
``face_filter.detector.command``), so a bag of ``face-filter detect`` and this node's stream of the
same video hold the same landmarks.

Why a child process: the face mesh runs in the detector environment (MediaPipe 0.10.21,
numpy 1.26) as ``python -m face_filter.detector.live`` (``detector_python``), the node in the
ROS environment (numpy 2.4.6, which the rest of face_filter is pinned to and tested with). That
environment has no rclpy (``make detector`` installs no ROS: importing it there is
``ModuleNotFoundError: No module named 'rclpy'``); the ROS wheels themselves do not exclude numpy
1.26 (pip resolves them into it, and rclpy 7.1.6 with mediapipe 0.10.21 in one process publishes),
so what the split buys is one numpy for all of face_filter's ROS code and a face mesh whose crash
(a C++ abort inside MediaPipe) ends the child, not the node. The child streams framed records
(``face_filter.detector.framing``) over a pipe; for the ``topic`` source the node sends it the
images over its stdin, keeping at most two in flight (newer ones are dropped and counted while
the face mesh is busy). A bad image is skipped with a throttled warning; a child that
dies is reported and restarted up to ``max_restarts`` times, after which the node exits with
status 1 and one line. A file source ends the node with status 0 once its last frame is
published and acknowledged.
"""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rclpy.duration import Duration
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from face_filter.core.layouts import LAYOUTS
from face_filter.detector.association import DEFAULT_GATE, DEFAULT_MAX_MISSED, FaceAssociator
from face_filter.detector.command import (
    CAMERA_INFO_TOPIC,
    DETECTOR_PYTHON_ENV,
    MEASURED,
    MEASURED_2D,
    camera_info_cdr,
    child_environment,
    choose_intrinsics,
    default_detector_python,
    pixels_cdr,
)
from face_filter.detector.framing import (
    STATUS_FAILED,
    FacesRecord,
    FramingError,
    ImageRecord,
    encode_image,
    read_record,
)
from face_filter.detector.geometry import DEFAULT_IPD_M, intrinsics_from_camera_info, measure
from face_filter.io.pointcloud_cdr import pointcloud2_cdr
from face_filter.nodes.common import (
    ParamSpec,
    StartupError,
    landmark_qos,
    qos_specs,
    run_node,
)
from face_filter.nodes.lifecycle import ManagedNode

try:  # hri_msgs comes with a ROS4HRI install, not from PyPI
    from hri_msgs.msg import IdsList
except ImportError:
    IdsList = None

NODE_NAME = "landmark_detector_node"
CHILD_MODULE = "face_filter.detector.live"
IMAGES_IN_FLIGHT = 2
SUBSCRIBER_WAIT_S = 30.0
FINAL_ACK_TIMEOUT_S = 10.0
CHILD_STOP_S = 3.0
ENCODINGS = {"rgb8": (3, None), "bgr8": (3, [2, 1, 0]), "rgba8": (4, None)}
ENCODINGS.update({"bgra8": (4, [2, 1, 0]), "mono8": (1, None)})

DETECTOR_SPECS = (
    ParamSpec(
        "source",
        "camera:0",
        "Frames from: a video file path, 'camera:N' (OpenCV camera index N), or 'topic' "
        "(sensor_msgs/Image on image_topic)",
        read_only=True,
        constraints="a video file, camera:N or 'topic'",
    ),
    ParamSpec(
        "image_topic", "/camera/image_raw", "Input images with source 'topic'", read_only=True
    ),
    ParamSpec(
        "camera_info_topic",
        CAMERA_INFO_TOPIC,
        "Output sensor_msgs/CameraInfo (the intrinsics used), one per frame",
        read_only=True,
    ),
    ParamSpec(
        "faces_namespace",
        "/humans/faces",
        "Prefix of the per-face output topics <faces_namespace>/<id>/landmarks/... (ROS4HRI)",
        read_only=True,
    ),
    ParamSpec(
        "layout",
        "upna54",
        "Which face-mesh points are published: 'upna54' (the filters' 54), 'ros4hri70', "
        "'mediapipe478'",
        choices=tuple(sorted(LAYOUTS)),
        read_only=True,
    ),
    ParamSpec(
        "fov_deg",
        0.0,
        "Horizontal field of view, degrees; 0 = camera_info_file or f = image width",
        low=0.0,
        high=179.0,
        read_only=True,
    ),
    ParamSpec(
        "camera_info_file",
        "",
        "CameraInfo YAML (camera_calibration) of the camera; empty = fov_deg or f = image width",
        read_only=True,
    ),
    ParamSpec(
        "ipd_m",
        DEFAULT_IPD_M,
        "Interpupillary-distance prior that scales the depth, m",
        low=0.03,
        high=0.1,
        read_only=True,
    ),
    ParamSpec(
        "max_faces", 4, "Most faces the mesh finds in a frame", low=1, high=16, read_only=True
    ),
    ParamSpec("static", False, "Detect afresh in every frame (no tracking)", read_only=True),
    ParamSpec(
        "gate",
        DEFAULT_GATE,
        "Face-id association gate, fraction of the face's bounding-box diagonal",
        low=0.01,
        high=10.0,
        read_only=True,
    ),
    ParamSpec(
        "max_missed",
        DEFAULT_MAX_MISSED,
        "Frames without a detection before a face id is closed",
        low=0,
        high=100_000,
        read_only=True,
    ),
    ParamSpec(
        "frame_id", "camera_optical_frame", "header.frame_id of every output", read_only=True
    ),
    ParamSpec(
        "rate_scale",
        1.0,
        "A file source plays at this multiple of its frame rate; 0 = as fast as the face mesh",
        low=0.0,
        high=100.0,
        read_only=True,
    ),
    ParamSpec(
        "detector_python",
        "",
        f"Python of the detector environment; empty = ${DETECTOR_PYTHON_ENV}, else "
        ".venv-detector/bin/python of the source checkout (make detector)",
        read_only=True,
    ),
    ParamSpec(
        "max_restarts",
        3,
        "Times a detector child that died is restarted before the node exits",
        low=0,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "wait_for_subscribers",
        0,
        "Before each output's first message, wait (up to 30 s) until it has this many matched "
        "subscribers",
        low=0,
        high=1000,
        read_only=True,
    ),
    *qos_specs("the inputs and outputs"),
)


@dataclass
class _FacePublishers:
    measured: object
    flat: object


class LandmarkDetectorNode(ManagedNode):
    """The node of the module docstring; ``done`` resolves to the exit code. Managed
    (:mod:`face_filter.nodes.lifecycle`): configure checks the parameters and files, activate
    creates the publishers and subscriptions and starts the child, deactivate stops it."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        self._child: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None
        super().__init__(node_name, DETECTOR_SPECS, **kwargs)

    def _configure(self) -> None:
        self.values = values = self.params
        self.source = _check_source(values["source"])
        self._camera = self.source.startswith("camera:")
        self.python = _check_python(values["detector_python"])
        self.camera_info, self.camera_info_name = _check_camera(
            values["camera_info_file"], values["fov_deg"]
        )
        self.layout = LAYOUTS[values["layout"]]
        self.qos = landmark_qos(values["qos_reliability"], values["qos_depth"])
        self.associator = FaceAssociator(values["gate"], values["max_missed"])
        self.counts = {"frames": 0, "failed_frames": 0, "bad_images": 0, "dropped_images": 0}
        self.restarts = 0
        self._intrinsics: dict[tuple[int, int], object] = {}
        self._faces: dict[str, _FacePublishers] = {}
        self._waited: set[int] = set()
        self._lock = threading.Lock()
        self._ended: queue.Queue[tuple[subprocess.Popen, int, str]] = queue.Queue()
        self._images: queue.Queue[bytes] | None = None
        self._child: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None
        self._stderr_tail: deque[str] = deque(maxlen=1)
        self._base_ns: int | None = None

    def _activate(self) -> None:
        values = self.values
        self._stopping = False
        self.camera_info_pub = self.create_publisher(
            CameraInfo, values["camera_info_topic"], self.qos
        )
        self.tracked_pub = None
        if IdsList is not None:
            self.tracked_pub = self.create_publisher(
                IdsList, f"{values['faces_namespace']}/tracked", self.qos
            )
        self._wake = self.create_guard_condition(self._on_child_end)
        if self.source == "topic":
            self.create_subscription(Image, values["image_topic"], self._on_image, self.qos)
        self._start_child()

    # -- the child -------------------------------------------------------------------------
    def _start_child(self) -> None:
        source = "stdin" if self.source == "topic" else self.source
        command = [str(self.python), "-m", CHILD_MODULE, "--source", source]
        command += ["--max-faces", str(self.values["max_faces"])]
        command += ["--rate-scale", str(self.values["rate_scale"])]
        command += ["--static"] if self.values["static"] else []
        child = subprocess.Popen(
            command,
            stdin=subprocess.PIPE if self.source == "topic" else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=child_environment(),
        )
        self._child, self._base_ns = child, None
        errors = threading.Thread(target=self._read_stderr, args=(child,), daemon=True)
        errors.start()
        self._reader = threading.Thread(target=self._read_faces, args=(child, errors), daemon=True)
        self._reader.start()
        if self.source == "topic":
            self._images = queue.Queue(maxsize=IMAGES_IN_FLIGHT)
            threading.Thread(
                target=self._write_images, args=(child, self._images), daemon=True
            ).start()

    def _read_stderr(self, child: subprocess.Popen) -> None:
        for raw in child.stderr:
            line = raw.decode(errors="replace").strip()
            if line:
                self._stderr_tail.append(line)
                self.get_logger().warning(f"detector: {line}")

    def _read_faces(self, child: subprocess.Popen, errors: threading.Thread) -> None:
        reason = ""
        try:
            while (record := read_record(child.stdout)) is not None:
                if not isinstance(record, FacesRecord):
                    raise FramingError("the child sent an image record")
                try:
                    self._publish(record)
                except Exception as err:  # noqa: BLE001 - a bad frame must not end the node
                    self.get_logger().error(f"frame {record.frame} not published: {err}")
        except FramingError as err:
            reason = f"bad stream from the detector ({err})"
            child.kill()
        except (OSError, ValueError) as err:  # the pipe closed under us at shutdown
            reason = str(err)
        code = child.wait()
        errors.join(CHILD_STOP_S)  # its last stderr line goes into the report
        self._ended.put((child, code, reason))
        if not self._stopping:  # destroy_node waits for this thread before the guard goes
            self._wake.trigger()

    def _write_images(self, child: subprocess.Popen, images: queue.Queue) -> None:
        while child.poll() is None:
            try:
                data = images.get(timeout=0.5)
            except queue.Empty:
                continue
            try:
                child.stdin.write(data)
                child.stdin.flush()
            except (BrokenPipeError, OSError, ValueError):
                return

    def _on_child_end(self) -> None:
        while not self._ended.empty():
            child, code, reason = self._ended.get()
            if self._stopping or child is not self._child or self.done.done():
                continue
            if code == 0 and not reason and self.source != "topic" and not self._camera:
                self._finish()  # the end of the file
                continue
            tail = self._stderr_tail[-1] if self._stderr_tail else "no message"
            what = reason or f"exited with status {code} ({tail})"
            if self.restarts < self.values["max_restarts"]:
                self.restarts += 1
                self.get_logger().error(
                    f"the detector child {what}; restart {self.restarts} of "
                    f"{self.values['max_restarts']}"
                )
                self.associator.reset()
                self._start_child()
                continue
            print(
                f"{NODE_NAME}: error: the detector child {what}, "
                f"after {self.restarts} restart(s) (max_restarts)",
                file=sys.stderr,
                flush=True,
            )
            self.done.set_result(1)

    def _finish(self) -> None:
        """The file has ended: wait until every output is acknowledged, then end with 0."""
        with self._lock:
            publishers = [self.camera_info_pub] + [
                p for face in self._faces.values() for p in (face.measured, face.flat)
            ]
        for publisher in publishers:
            publisher.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT_S))
        self.get_logger().info(f"end of {self.source}: {self.counts['frames']} frames")
        self.done.set_result(0)

    def stop_child(self) -> None:
        """End the child (stdin closed, SIGTERM, SIGKILL after a grace period)."""
        self._stopping = True
        child = self._child
        if child is None or child.poll() is not None:
            return
        if child.stdin is not None:
            try:
                child.stdin.close()
            except OSError:
                pass
        child.terminate()
        try:
            child.wait(CHILD_STOP_S)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()

    def _deactivate(self) -> None:
        """Stop the child, then wait for its reader thread (it ends at the child's end of stream
        and its stderr reader's join), so that it never triggers a destroyed guard condition."""
        self.stop_child()
        if self._reader is not None:
            self._reader.join(2 * CHILD_STOP_S)
        self._faces = {}
        self.associator.reset()

    # -- images in (topic source) ----------------------------------------------------------
    def _on_image(self, msg: Image) -> None:
        try:
            rgb = image_to_rgb(msg)
        except ValueError as err:
            self.counts["bad_images"] += 1
            self.get_logger().warning(
                f"image skipped: {err} ({self.counts['bad_images']} so far)",
                throttle_duration_sec=5.0,
            )
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        images = self._images
        try:
            images.put_nowait(encode_image(ImageRecord(stamp, rgb)))
        except queue.Full:
            self.counts["dropped_images"] += 1

    # -- faces out -------------------------------------------------------------------------
    def intrinsics(self, width: int, height: int):
        """The intrinsics of a ``width`` × ``height`` frame (cached)."""
        key = (width, height)
        if key not in self._intrinsics:
            fov = self.values["fov_deg"] or None
            self._intrinsics[key] = choose_intrinsics(
                width, height, self.camera_info, fov, name=self.camera_info_name
            )
        return self._intrinsics[key]

    def _publish(self, record: FacesRecord) -> None:
        self.counts["frames"] += 1
        if record.status == STATUS_FAILED:
            self.counts["failed_frames"] += 1
        camera = self.intrinsics(record.width, record.height)
        if self.source == "topic":
            stamp = int(record.stamp_ns)
        else:
            if self._base_ns is None:
                self._base_ns = self.get_clock().now().nanoseconds - int(record.stamp_ns)
            stamp = self._base_ns + int(record.stamp_ns)
        ids = self.associator.step(list(record.points))
        metres, pixels = measure(record.points, self.layout, camera, self.values["ipd_m"])
        open_ids = self.associator.open_ids()
        self._close_faces(set(open_ids))
        frame_id = self.values["frame_id"]
        sec, nanosec = divmod(stamp, 1_000_000_000)
        self._send(self.camera_info_pub, camera_info_cdr(camera, stamp, frame_id))
        n = self.layout.n_landmarks
        for face_id in open_ids:
            face = self._face(face_id)
            if face_id in ids:
                row = ids.index(face_id)
                points_m, points_px = metres[row], pixels[row]
            else:
                points_m, points_px = np.full((n, 3), np.nan), np.full((n, 2), np.nan)
            self._send(face.measured, pointcloud2_cdr(points_m, sec, nanosec, frame_id))
            self._send(face.flat, pixels_cdr(points_px, stamp, frame_id))
        if self.tracked_pub is not None:
            msg = IdsList()
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            msg.header.frame_id = frame_id
            msg.ids = list(open_ids)
            self._send(self.tracked_pub, msg)

    def _send(self, publisher, message) -> None:
        wanted = self.values["wait_for_subscribers"]
        if wanted and id(publisher) not in self._waited:
            deadline = time.monotonic() + SUBSCRIBER_WAIT_S
            while publisher.get_subscription_count() < wanted and time.monotonic() < deadline:
                time.sleep(0.01)
            self._waited.add(id(publisher))
        publisher.publish(message)

    def _face(self, face_id: str) -> _FacePublishers:
        with self._lock:
            if face_id not in self._faces:
                prefix = f"{self.values['faces_namespace']}/{face_id}"
                self._faces[face_id] = _FacePublishers(
                    self.create_publisher(PointCloud2, f"{prefix}/{MEASURED}", self.qos),
                    self.create_publisher(PointCloud2, f"{prefix}/{MEASURED_2D}", self.qos),
                )
            return self._faces[face_id]

    def _close_faces(self, open_ids: set[str]) -> None:
        with self._lock:
            for face_id in [f for f in self._faces if f not in open_ids]:
                face = self._faces.pop(face_id)
                self.destroy_publisher(face.measured)
                self.destroy_publisher(face.flat)


def image_to_rgb(msg: Image) -> np.ndarray:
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


def _check_source(source: str) -> str:
    if source == "topic":
        return source
    if source.startswith("camera:"):
        if source[len("camera:") :].isdigit():
            return source
        raise StartupError(
            f"invalid parameter 'source' = {source!r}: a camera is camera:N, N an integer"
        )
    if not Path(source).is_file():
        raise StartupError(
            f"invalid parameter 'source' = {source!r}: no such file "
            "(must be a video file, camera:N or 'topic')"
        )
    return source


def _check_python(value: str) -> Path:
    python = Path(value) if value else default_detector_python()
    if not python.exists():
        raise StartupError(
            f"invalid parameter 'detector_python' = {value!r}: no detector environment "
            f"({python} is missing): run `make detector` first, or set detector_python"
        )
    return python


def _check_camera(path: str, fov_deg: float):
    if not path:
        return None, None
    if fov_deg:
        raise StartupError(
            "invalid parameter 'fov_deg': give fov_deg or camera_info_file, not both"
        )
    import yaml

    name = f"camera_info_file {path}"
    try:
        data = yaml.safe_load(Path(path).read_text())
        intrinsics_from_camera_info(data, f"invalid parameter '{name}'")
    except OSError as err:
        raise StartupError(f"invalid parameter 'camera_info_file' = {path!r}: {err.strerror}")
    except (yaml.YAMLError, ValueError) as err:
        raise StartupError(f"invalid parameter 'camera_info_file' = {path!r}: {err}")
    return data, f"invalid parameter '{name}'"


def main(args: Sequence[str] | None = None) -> int:
    return run_node(LandmarkDetectorNode, args)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
