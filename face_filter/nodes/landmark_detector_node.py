"""The landmark detector node: MediaPipe's face mesh live, publishing what ``face-filter detect``
writes into its bags.

Source (``source``): a video file (its frames at the container's rate × ``rate_scale``), an OpenCV
camera ``camera:N``, or ``topic`` (``sensor_msgs/Image`` on ``image_topic``; encodings rgb8,
bgr8, rgba8, bgra8, mono8). For each frame it publishes, stamped with the frame's time (file and
camera: the node clock at the first frame plus the frame's time from the first; topic: the
image's own stamp):

- for every open face id ``<id>`` (``face_filter.detector.association``: ids ``f00000``, … by
  nearest centroid within ``gate`` × the face's size, closed after ``max_missed`` frames unseen),
  ``<faces_namespace>/<id>/landmarks/measured`` (PointCloud2 FLOAT32 x, y, z, metres, optical
  frame ``frame_id``; all-NaN in a frame where the open face was not seen) and
  ``.../landmarks/measured_2d`` (FLOAT32 u, v, pixels), the ``layout``'s points measured by
  ``face_filter.detector.geometry.measure`` (face-size depth prior ``ipd_m``);
- ``<faces_namespace>/tracked`` (hri_msgs/IdsList: the open ids) when ``hri_msgs`` imports;
- a CameraInfo (the intrinsics used) only where nobody else does (``publish_camera_info``).

The camera (image_transport's convention): its CameraInfo is ``camera_info_topic``, by default
the sibling of ``image_topic`` (``/camera/image_raw`` → ``/camera/camera_info``). With ``topic``
the node reads the camera's CameraInfo there and measures with its K (``camera_info_file`` or
``fov_deg``, when given, override it; f = image width is the last fallback, said in one line, as
is a CameraInfo whose size is not the image's); it publishes none of its own unless
``publish_camera_info`` is ``always`` (then on ``~/camera_info``, never beside the camera's).
With a file or ``camera:N`` the node is the camera: ``auto`` publishes the intrinsics it used on
``camera_info_topic``, so head_pose_node finds them where it looks by default.

Images: sensor-data QoS by default (``image_qos_reliability`` best_effort, which matches reliable
and best-effort cameras; ``image_qos_depth`` 5, so a scheduling hiccup is a counted drop, not a
silent one in the DDS queue), and the newest frame wins
(:class:`~face_filter.nodes.detector_support.LatestFrame`: one image waits, one is in the face
mesh; older ones are dropped and counted). /diagnostics (every ``diagnostics_period_s``): image
and frame rates, drops, face-mesh time, faces per frame, the intrinsics' source.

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
images over its stdin, one at a time. Its stderr is logged (MediaPipe's chatter at DEBUG). A bad
image is skipped with a throttled warning; a child that
dies is reported and restarted up to ``max_restarts`` times, after which the node exits with
status 1 and one line. A file source ends the node with status 0 once its last frame is
published and acknowledged; Ctrl-C ends it quietly (frames the child still answers after the
context is shut down are not published).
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

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from face_filter.core.layouts import LAYOUTS
from face_filter.detector.command import (
    MEASURED,
    MEASURED_2D,
    child_environment,
    choose_intrinsics,
)
from face_filter.detector.framing import (
    STATUS_FAILED,
    FacesRecord,
    FramingError,
    ImageRecord,
    encode_image,
    read_record,
)
from face_filter.detector.step import CAMERA_INFO, DetectionStep
from face_filter.io.diagnostics_cdr import diagnostic_array_cdr
from face_filter.nodes.common import (
    landmark_qos,
    run_node,
)
from face_filter.nodes.detector_params import (
    DETECTOR_SPECS,
    check_camera,
    check_python,
    check_source,
)
from face_filter.nodes.detector_support import (
    DetectorHealth,
    LatestFrame,
    camera_info_topic_of,
    child_log_level,
    describe,
    image_to_rgb,
    intrinsics_of_camera_info,
)
from face_filter.nodes.lifecycle import ManagedNode

try:  # hri_msgs comes with a ROS4HRI install, not from PyPI
    from hri_msgs.msg import IdsList
except ImportError:
    IdsList = None

NODE_NAME = "landmark_detector_node"
CHILD_MODULE = "face_filter.detector.live"
SUBSCRIBER_WAIT_S = 30.0
FINAL_ACK_TIMEOUT_S = 10.0
CHILD_STOP_S = 3.0
WARNING_THROTTLE_S = 5.0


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
        self.source = check_source(values["source"])
        self._topic = self.source == "topic"
        self._camera = self.source.startswith("camera:")
        self.python = check_python(values["detector_python"])
        self.camera_info, self.camera_info_name = check_camera(
            values["camera_info_file"], values["fov_deg"]
        )
        self.info_topic = values["camera_info_topic"] or camera_info_topic_of(
            values["image_topic"]
        )
        self.layout = LAYOUTS[values["layout"]]
        self.qos = landmark_qos(values["qos_reliability"], values["qos_depth"])
        self.step = DetectionStep(
            self.layout,
            values["gate"],
            values["max_missed"],
            values["ipd_m"],
            values["faces_namespace"],
            values["frame_id"],
        )
        self.counts = {"frames": 0, "failed_frames": 0, "bad_images": 0}
        self.health = DetectorHealth()
        self.restarts = 0
        self._intrinsics: dict[tuple[int, int], object] = {}
        self._camera_intrinsics = None  # the camera's CameraInfo (source topic)
        self._intrinsics_state = ""  # what the last intrinsics line said
        self._uncalibrated = False  # the camera's CameraInfo came without K
        self.intrinsics_source = ""
        self._faces: dict[str, _FacePublishers] = {}
        self._waited: set[int] = set()
        self._lock = threading.Lock()
        self._ended: queue.Queue[tuple[subprocess.Popen, int, str]] = queue.Queue()
        self._slot: LatestFrame | None = None
        self._child: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None
        self._stderr_tail: deque[str] = deque(maxlen=1)
        self._base_ns: int | None = None

    def _activate(self) -> None:
        values = self.values
        self._stopping = False
        self.camera_info_pub = self._camera_info_publisher(values["publish_camera_info"])
        self.step.camera_info = self.camera_info_pub is not None
        self.tracked_pub = None
        if IdsList is not None:
            self.tracked_pub = self.create_publisher(
                IdsList, f"{values['faces_namespace']}/tracked", self.qos
            )
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._wake = self.create_guard_condition(self._on_child_end)
        if self._topic:
            image_qos = landmark_qos(values["image_qos_reliability"], values["image_qos_depth"])
            self.create_subscription(Image, values["image_topic"], self._on_image, image_qos)
            self.create_subscription(
                CameraInfo,
                self.info_topic,
                self._on_camera_info,
                landmark_qos(values["image_qos_reliability"], 1),
            )
        self.create_timer(values["diagnostics_period_s"], self._publish_diagnostics)
        self._start_child()
        self.get_logger().info(self._startup_line())

    def _camera_info_publisher(self, mode: str):
        """The CameraInfo publisher ``publish_camera_info`` asks for (module docstring), or
        None."""
        if mode == "never" or (mode == "auto" and self._topic):
            return None
        topic = "~/camera_info" if self._topic else self.info_topic
        return self.create_publisher(CameraInfo, topic, self.qos)

    def _startup_line(self) -> str:
        """One line: what the node reads and publishes."""
        v = self.values
        if self._topic:
            reads = (
                f"{v['image_topic']} (Image, {v['image_qos_reliability']}, depth "
                f"{v['image_qos_depth']}, newest frame wins) and {self.info_topic} (CameraInfo)"
            )
        else:
            reads = self.source
        outputs = [f"{v['faces_namespace']}/<id>/{MEASURED}", f"{MEASURED_2D}"]
        if self.tracked_pub is not None:
            outputs.append(self.tracked_pub.topic_name)
        if self.camera_info_pub is not None:
            outputs.append(f"{self.camera_info_pub.topic_name} (CameraInfo)")
        outputs.append("/diagnostics")
        if self.camera_info is not None or v["fov_deg"]:
            intrinsics = self.camera_info_name or f"fov_deg {v['fov_deg']}"
        elif self._topic:
            intrinsics = f"the CameraInfo on {self.info_topic} (f = image width until one comes)"
        else:
            intrinsics = "f = image width"
        return (
            f"reads {reads}; publishes {', '.join(outputs)}; layout {v['layout']}, intrinsics "
            f"from {intrinsics}"
        )

    # -- the child -------------------------------------------------------------------------
    def _start_child(self) -> None:
        source = "stdin" if self._topic else self.source
        command = [str(self.python), "-m", CHILD_MODULE, "--source", source]
        command += ["--max-faces", str(self.values["max_faces"])]
        command += ["--rate-scale", str(self.values["rate_scale"])]
        command += ["--static"] if self.values["static"] else []
        child = subprocess.Popen(
            command,
            stdin=subprocess.PIPE if self._topic else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=child_environment(),
        )
        self._child, self._base_ns = child, None
        if self._slot is not None:
            self._slot.close()
        self._slot = LatestFrame() if self._topic else None
        errors = threading.Thread(target=self._read_stderr, args=(child,), daemon=True)
        errors.start()
        self._reader = threading.Thread(
            target=self._read_faces, args=(child, errors, self._slot), daemon=True
        )
        self._reader.start()
        if self._slot is not None:
            threading.Thread(
                target=self._write_images, args=(child, self._slot), daemon=True
            ).start()

    def _read_stderr(self, child: subprocess.Popen) -> None:
        logger = self.get_logger()
        for raw in child.stderr:
            line = raw.decode(errors="replace").strip()
            if not line:
                continue
            level = child_log_level(line)
            if level == "debug":
                logger.debug(f"detector: {line}")
                continue
            self._stderr_tail.append(line)
            if level == "error":  # rclpy's logger wants one severity per call site
                logger.error(f"detector: {line}")
            else:
                logger.warning(f"detector: {line}")

    def _read_faces(
        self, child: subprocess.Popen, errors: threading.Thread, slot: LatestFrame | None
    ) -> None:
        reason = ""
        try:
            while (record := read_record(child.stdout)) is not None:
                if not isinstance(record, FacesRecord):
                    raise FramingError("the child sent an image record")
                if slot is not None:
                    slot.answered()
                if self._stopping or not self.context.ok():
                    continue  # shutting down: nothing can be published any more
                try:
                    self._publish(record)
                except Exception as err:  # noqa: BLE001 - a bad frame must not end the node
                    if self.context.ok() and not self._stopping:
                        self.get_logger().error(f"frame {record.frame} not published: {err}")
        except FramingError as err:
            reason = f"bad stream from the detector ({err})"
            child.kill()
        except (OSError, ValueError) as err:  # the pipe closed under us at shutdown
            reason = str(err)
        code = child.wait()
        errors.join(CHILD_STOP_S)  # its last stderr line goes into the report
        self._ended.put((child, code, reason))
        if not self._stopping and self.context.ok():  # destroy_node waits for this thread
            self._wake.trigger()

    @staticmethod
    def _write_images(child: subprocess.Popen, slot: LatestFrame) -> None:
        """Send the newest image whenever the child has answered the last one."""
        while child.poll() is None and not slot.closed:
            data = slot.take(timeout_s=0.5)
            if data is None:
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
            if code == 0 and not reason and not self._topic and not self._camera:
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
                self.step.reset()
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
            publishers = [p for p in (self.camera_info_pub,) if p is not None] + [
                p for face in self._faces.values() for p in (face.measured, face.flat)
            ]
        for publisher in publishers:
            publisher.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT_S))
        self.get_logger().info(f"end of {self.source}: {self.counts['frames']} frames")
        self.done.set_result(0)

    def stop_child(self) -> None:
        """End the child (stdin closed, SIGTERM, SIGKILL after a grace period)."""
        self._stopping = True
        if self._slot is not None:
            self._slot.close()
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
        self.step.reset()

    # -- the camera (topic source) ---------------------------------------------------------
    def _on_image(self, msg: Image) -> None:
        try:
            rgb = image_to_rgb(msg)
        except ValueError as err:
            self.counts["bad_images"] += 1
            self.get_logger().warning(
                f"image skipped: {err} ({self.counts['bad_images']} so far)",
                throttle_duration_sec=WARNING_THROTTLE_S,
            )
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        dropped = self._slot.put(encode_image(ImageRecord(stamp, rgb)))
        self.health.image(dropped)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        """The camera's intrinsics; a change of K is said (throttled): two publishers on one
        topic, or a camera recalibrated while running."""
        camera = intrinsics_of_camera_info(msg, self.info_topic)
        previous = self._camera_intrinsics
        if camera is not None and previous is not None and describe(camera) != describe(previous):
            self.get_logger().warning(
                f"the CameraInfo on {self.info_topic} changed: {describe(previous)} -> "
                f"{describe(camera)} (two publishers on one topic?)",
                throttle_duration_sec=WARNING_THROTTLE_S,
            )
        self._uncalibrated = camera is None and previous is None
        self._camera_intrinsics = camera if camera is not None else previous

    def _say(self, state: str, text: str, warn: bool = True) -> None:
        """Log ``text`` once per change of the intrinsics' ``state``."""
        if state != self._intrinsics_state:
            self._intrinsics_state = state
            if warn:  # rclpy's logger wants one severity per call site
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)

    def intrinsics(self, width: int, height: int):
        """The intrinsics of a ``width`` × ``height`` frame (module docstring's order)."""
        camera = self._camera_intrinsics
        explicit = self.camera_info is not None or bool(self.values["fov_deg"])
        if self._topic and not explicit:
            if camera is not None and (camera.width, camera.height) == (width, height):
                self._say("camera", f"intrinsics from {camera.source}: {describe(camera)}", False)
                self.intrinsics_source = camera.source
                return camera
            fallback = self._fallback(width, height)
            if camera is not None:
                why = f"the CameraInfo on {self.info_topic} is for {camera.width}x{camera.height}"
            elif self._uncalibrated:
                why = f"the CameraInfo on {self.info_topic} has no K or size (uncalibrated)"
            else:
                why = f"no CameraInfo on {self.info_topic} yet"
            self._say(
                f"fallback {why}",
                f"{why}: measuring the {width}x{height} images with {fallback.source} "
                f"({describe(fallback)})",
            )
            self.intrinsics_source = f"{fallback.source} (fallback)"
            return fallback
        return self._fallback(width, height)

    def _fallback(self, width: int, height: int):
        """camera_info_file, fov_deg or f = width for this frame size (cached)."""
        key = (width, height)
        if key not in self._intrinsics:
            fov = self.values["fov_deg"] or None
            self._intrinsics[key] = choose_intrinsics(
                width, height, self.camera_info, fov, name=self.camera_info_name
            )
        self.intrinsics_source = self._intrinsics[key].source
        return self._intrinsics[key]

    # -- faces out -------------------------------------------------------------------------
    def _publish(self, record: FacesRecord) -> None:
        """One frame of the child: the step's outputs (:class:`DetectionStep`), each on its
        publisher (a face's are made at its first frame and destroyed when it closes)."""
        self.counts["frames"] += 1
        self.health.frame(len(record.points), record.process_ms)
        if record.status == STATUS_FAILED:
            self.counts["failed_frames"] += 1
        camera = self.intrinsics(record.width, record.height)
        if self._topic:
            stamp = int(record.stamp_ns)
        else:
            if self._base_ns is None:
                self._base_ns = self.get_clock().now().nanoseconds - int(record.stamp_ns)
            stamp = self._base_ns + int(record.stamp_ns)
        result = self.step.process(record.points, camera, stamp)
        self._close_faces(set(result.open_ids))
        for face_id in result.open_ids:
            self._face(face_id)
        for output in result.outputs:
            publisher = self._publisher(output.topic)
            if publisher is not None:
                self._send(publisher, output.payload)

    def _publisher(self, topic: str):
        """The publisher of a step output's topic (None: not published here)."""
        if topic == CAMERA_INFO:
            return self.camera_info_pub
        if topic == self.step.tracked_topic:
            return self.tracked_pub
        face_id = topic[len(self.step.namespace) + 1 :].split("/", 1)[0]
        face = self._faces[face_id]
        return face.measured if topic.endswith(MEASURED) else face.flat

    def _publish_diagnostics(self) -> None:
        """One DiagnosticStatus ``<node>: face mesh`` (:class:`DetectorHealth`'s keys)."""
        counts = {k: v for k, v in self.counts.items() if k != "frames"}
        counts.update(restarts=self.restarts, faces_open=len(self._faces))
        extra = {"intrinsics": self.intrinsics_source or "none yet", "source": self.source}
        status = self.health.status(f"{self.get_fully_qualified_name()}: face mesh", counts, extra)
        sec, nanosec = divmod(self.get_clock().now().nanoseconds, 1_000_000_000)
        self.diagnostics_pub.publish(diagnostic_array_cdr(sec, nanosec, "", [status]))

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
                self._faces[face_id] = _FacePublishers(
                    self.create_publisher(
                        PointCloud2, self.step.topic(face_id, MEASURED), self.qos
                    ),
                    self.create_publisher(
                        PointCloud2, self.step.topic(face_id, MEASURED_2D), self.qos
                    ),
                )
            return self._faces[face_id]

    def _close_faces(self, open_ids: set[str]) -> None:
        with self._lock:
            for face_id in [f for f in self._faces if f not in open_ids]:
                face = self._faces.pop(face_id)
                self.destroy_publisher(face.measured)
                self.destroy_publisher(face.flat)


def main(args: Sequence[str] | None = None) -> int:
    return run_node(LandmarkDetectorNode, args)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
