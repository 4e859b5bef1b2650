"""``head_pose_node``: landmarks → rigid-head pose filter → head pose, transform, landmarks.

``model`` ``rigid_head_3d`` (input ``landmarks/measured``, x, y, z m) or ``rigid_head_2d``
(``landmarks/measured_2d``, u v px), ``filter_type`` ekf or ukf (docs/results/POSE.md). Parameters:
rows of :func:`face_filter.pipeline.head_pose.head_pose_params` (the ``pose.*`` noise and UKF
parameters change live, the rest is read-only); the face model and camera are read once at
start-up (a missing file is a one-line start-up error). Each face's messages go through a
:class:`~face_filter.pipeline.head_pose.HeadPoseStep`, which ``face-filter replay`` also runs.

The faces of one camera frame (their messages, which arrive together, share the stamp) are
stepped together (:func:`~face_filter.pipeline.head_pose.process_frame`: one batched filter
step, bit for bit each face's own, so replay's message-by-message step gives the same outputs);
their REP-155 frames go out as one TFMessage, and an output with no subscriber
(``get_subscription_count`` of its publisher, /tf's for the frames) is not built.

Outputs per face (layout in :mod:`face_filter.pipeline.head_pose`): ``landmarks/filtered``
(reconstructed from the pose), ``head_pose`` (geometry_msgs/PoseWithCovarianceStamped),
``head_pose/transform`` (geometry_msgs/TransformStamped, child frame ``face_<id>``); with
``broadcast_tf`` the REP-155 frames ``<hri.frame_prefix>face_<id>`` and ``gaze_<id>`` on /tf
(:mod:`face_filter.nodes.faces`); ``hri.rep155_pose`` puts ``head_pose`` and the transform in the
``face_<id>`` convention. A numerical failure of the filter resets that face and is counted as
``numerical_resets``. Faces, rejections, ``~/reset``, QoS and the frame check:
:mod:`face_filter.nodes.base` (the one place that handles faces).

ROS4HRI (:mod:`face_filter.pipeline.hri`): with ``hri.input`` the node follows
``<faces_namespace>/tracked`` (hri_msgs/IdsList), reads each listed face's
``<faces_namespace>/<id>/landmarks`` (hri_msgs/FacialLandmarks) and retires a face when it leaves
the list (or after ``face_timeout_s`` of the node clock without a message: ROS time, so /clock
under use_sim_time). With ``rigid_head_2d`` the intrinsics come from the camera's
sensor_msgs/CameraInfo on ``camera.info_topic`` (``/camera/camera_info``, where a camera driver
and landmark_detector_node put it; sensor-data QoS, so reliable and best-effort publishers both
match); the ``camera.*`` parameters are the fallback until one arrives, said in one line if none
has come after 2 s, and the faces posed with it start again with the camera's K. A CameraInfo
that changes K later is adopted and said (throttled: two publishers on one topic?). A 70-point
face model adds ``<faces_namespace>/<id>/<hri.landmarks_topic>`` (FacialLandmarks).
``hri.publish_tracked`` publishes ``<faces_namespace>/tracked`` itself.

The landmark filter nodes (``ekf_node``, ``ukf_node``, ``filter_node``) refuse the pose models
with a one-line start-up error pointing here.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, PointCloud2

from face_filter.core.faces import TooManyFacesError, face_topic
from face_filter.io.pointcloud import MalformedCloudError
from face_filter.nodes.base import WARNING_THROTTLE_S, FaceTrack, TrackingNode
from face_filter.nodes.common import StartupError, drain_queued, executor_name, run_node
from face_filter.nodes.faces import tf_publisher
from face_filter.pipeline.head_pose import (
    INPUT_TOPICS,
    TF_TOPIC,
    HeadPoseStep,
    Measurement,
    face_model_line,
    head_pose_params,
    head_pose_settings,
    load_camera,
    load_face_model,
    process_frame,
)
from face_filter.pipeline.hri import (
    LANDMARKS_TOPIC,
    N_HRI_LANDMARKS,
    camera_from_info,
    tracked_topic,
)

try:  # hri_msgs: a native ROS4HRI install, or built into the venv from interfaces/
    from hri_msgs.msg import FacialLandmarks, IdsList
except ImportError:
    FacialLandmarks = IdsList = None

CAMERA_INFO_WAIT_S = 2.0
_ID_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")


class HeadPoseNode(TrackingNode):
    """The head-pose filter node, one pose tracker per face (module docstring)."""

    STATUS_NAME = "head pose filter"
    PRODUCT = "head_pose"

    def __init__(self, node_name: str = "head_pose_node", **node_kwargs) -> None:
        self.image_size: tuple[int, int] | None = None
        self.landmark_subscriptions: dict[str, object] = {}
        self.tracked_pub = None
        self._tracked_sent: list[str] | None = None
        self._pending: list[tuple[FaceTrack, Measurement, float]] = []
        self._collecting = False
        self._defer = executor_name() != "events"
        self._flush_guard = None
        super().__init__(node_name, head_pose_params(), **node_kwargs)

    def _activate(self) -> None:
        """The base's entities, then /tf, ``camera_info``, ``<faces_namespace>/tracked``."""
        super()._activate()
        self.tf = tf_publisher(self, self.settings.faces.broadcast_tf)
        if self.tf is not None:
            self.node_outputs[TF_TOPIC] = self.tf
        s = self.settings
        self.intrinsics_source = "camera.* fallback"
        if s.model == "rigid_head_2d":
            self.create_subscription(
                CameraInfo, s.camera.info_topic, self._on_camera_info, qos_profile_sensor_data
            )
            self._info_wait = self.create_timer(CAMERA_INFO_WAIT_S, self._no_camera_info)
        if s.hri.publish_tracked:
            self.tracked_pub = self.create_publisher(IdsList, tracked_topic(s.faces.namespace), 10)
            self.create_timer(min(s.faces.timeout_s / 4, 0.25), self._publish_tracked)
        self.get_logger().info(
            f"{s.filter_type} / {s.model} / {s.implementation} head pose filter on "
            f"{s.n_landmarks} landmarks, faces: {self.source}"
        )

    @property
    def input_topic(self) -> str:
        return self.settings.input_topic

    def _profile_input_topic(self, values: dict) -> str:
        return INPUT_TOPICS.get(values.get("model"), INPUT_TOPICS["rigid_head_3d"])

    def _settings(self, values: dict):
        return head_pose_settings(values)

    def _prepare(self) -> None:
        """The face model (None: estimated per face) and, for rigid_head_2d, the camera;
        ``hri.input`` makes the faces those of ``<faces_namespace>/tracked``."""
        try:
            self.face_model_m = load_face_model(self.settings)
            self.camera = load_camera(self.settings)
        except (ValueError, OSError) as err:
            raise self._startup_error(err) from None
        self.get_logger().info(face_model_line(self.settings))
        if self.settings.hri.input:
            self._require_hri_msgs("hri.input")
            self.source = "hri"
        if self.settings.hri.publish_tracked:
            self._require_hri_msgs("hri.publish_tracked")

    @staticmethod
    def _require_hri_msgs(parameter: str) -> None:
        if IdsList is None:
            raise StartupError(
                f"invalid parameter '{parameter}' = true: hri_msgs is not importable (a ROS4HRI "
                "install, or `make venv` which builds it)"
            )

    # -- a camera frame's faces, batched ---------------------------------------------------
    def _subscribe_inputs(self) -> None:
        """The faces of a camera frame arrive together; their messages are queued and stepped
        as one frame (:meth:`_flush`): the one input topic (``face_id_source`` none, frame_id)
        is drained in its callback, which then flushes; per-face topics (namespace, hri.input)
        queue, and a guard condition flushes once the executor has run the subscriptions ready
        with them. Under the events executor every callback flushes at once."""
        if self._defer:
            self._flush_guard = self.create_guard_condition(self._flush)
        if self.source == "hri":
            topic = tracked_topic(self.settings.faces.namespace)
            self.create_subscription(IdsList, topic, self._on_tracked, 10)
        elif self.source == "namespace" or not self._defer:
            super()._subscribe_inputs()
        else:
            subscription = None

            def on_message(cdr: bytes) -> None:
                self._collecting = True
                try:
                    self._handle_measurement(cdr, None)
                    drain_queued(subscription, lambda c: self._handle_measurement(c, None))
                finally:
                    self._collecting = False
                self._flush()

            subscription = self.create_subscription(
                PointCloud2, self.input_topic, on_message, self.qos, raw=True
            )

    def _run_step(self, face: FaceTrack, msg) -> Measurement:
        """Only decode the cloud: the filter runs on the frame's batch (:meth:`_flush`)."""
        return face.step.measure(msg)

    def _accept(self, face: FaceTrack, measurement: Measurement, start_s: float) -> None:
        self._queue(face, measurement, start_s)

    def _queue(self, face: FaceTrack, measurement: Measurement, start_s: float) -> None:
        self._pending.append((face, measurement, start_s))
        if self._collecting:
            return
        if self._flush_guard is None:
            self._flush()
        elif len(self._pending) == 1:
            self._flush_guard.trigger()

    def _flush(self) -> None:
        """Every queued message, grouped into camera frames by stamp (a face's messages keep
        their order: one that would come before its face's message in an earlier group starts
        a new group), each frame through :func:`process_frame`."""
        pending, self._pending = self._pending, []
        groups: list[list[tuple[FaceTrack, Measurement, float]]] = []
        group_of_stamp: dict[int, int] = {}
        last_group: dict[int, int] = {}
        for item in pending:
            face_key, stamp = id(item[0]), item[1].stamp_ns
            g = group_of_stamp.get(stamp)
            if g is None or last_group.get(face_key, -1) > g:
                g = group_of_stamp[stamp] = len(groups)
                groups.append([])
            groups[g].append(item)
            last_group[face_key] = max(last_group.get(face_key, -1), g)
        for items in groups:
            self._process_frame(items)

    def _process_frame(self, items: list[tuple[FaceTrack, Measurement, float]]) -> None:
        """One camera frame's faces: one batched step, the outputs that have a subscriber (the
        frame's REP-155 frames, one TFMessage, come with the last face's result)."""
        live = [item for item in items if self._is_live(item[0])]
        tf_wanted = self.tf is not None and self.tf.get_subscription_count() > 0
        frames = {TF_TOPIC} if tf_wanted else set()
        wanted = [face.outputs.wanted() | frames for face, _, _ in live]
        results = process_frame([(face.step, m) for face, m, _ in live], wanted)
        for (face, _, start_s), result in zip(live, results):
            self._publish_output(face, result, start_s)

    def _is_live(self, face: FaceTrack) -> bool:
        """The face is still held (hri.input may have retired it while its message waited)."""
        return face is self.single or self.faces.entries.get(face.face_id) is face

    # -- ROS4HRI input -----------------------------------------------------------------------

    def _on_tracked(self, msg) -> None:
        """Follow the detector's tracked list: subscribe to each new face's landmarks, retire
        the faces that left it."""
        ids = [i for i in msg.ids if i and set(i) <= _ID_CHARS and not i[0].isdigit()]
        if len(ids) != len(msg.ids):
            self.get_logger().warning(
                f"tracked ids {sorted(set(msg.ids) - set(ids))} are not ROS name tokens "
                "(letters, digits, _; not starting with a digit): ignored",
                throttle_duration_sec=WARNING_THROTTLE_S,
            )
        for face_id in ids:
            if face_id not in self.landmark_subscriptions:
                topic = face_topic(self.settings.faces.namespace, face_id, LANDMARKS_TOPIC)
                self.landmark_subscriptions[face_id] = self.create_subscription(
                    FacialLandmarks,
                    topic,
                    lambda m, face_id=face_id: self._handle_landmarks(m, face_id),
                    self.qos,
                )
        for face_id in set(self.landmark_subscriptions) - set(ids):
            self.destroy_subscription(self.landmark_subscriptions.pop(face_id))
            face = self.faces.remove(face_id)
            if face is not None:
                self._retire(face_id, face, "(left the tracked list)")

    def _handle_landmarks(self, msg, face_id: str) -> None:
        """One hri_msgs/FacialLandmarks of a tracked face: decoded and queued (:meth:`_queue`)."""
        start_s = time.perf_counter()
        self.received += 1
        self.window.received += 1
        try:
            face = self.faces.seen(face_id, self._now_ns())
            measurement = face.step.measure_hri(msg)
        except (MalformedCloudError, TooManyFacesError) as err:
            self._reject(f"face {face_id!r}: {err}")
            return
        self._queue(face, measurement, start_s)

    def _no_camera_info(self) -> None:
        """Said once: no CameraInfo yet, so the camera.* fallback poses."""
        self._info_wait.cancel()
        if self.intrinsics_source == "camera.* fallback":
            self.get_logger().warning(
                f"no CameraInfo on {self.settings.camera.info_topic} after {CAMERA_INFO_WAIT_S} "
                f"s: posing with the camera.* fallback ({_describe(self.camera)}); set "
                "camera.info_topic to the camera's"
            )

    def _on_camera_info(self, msg) -> None:
        """New intrinsics (K) and image size into every face (and the faces to come); the first
        CameraInfo restarts the faces posed with the fallback (module docstring)."""
        camera = camera_from_info(msg)
        topic = self.settings.camera.info_topic
        if camera is None:
            self.get_logger().warning(
                f"CameraInfo on {topic} without intrinsics (K unset): keeping the camera.* ones",
                throttle_duration_sec=WARNING_THROTTLE_S,
            )
            return
        if msg.width > 0 and msg.height > 0:
            self.image_size = (int(msg.width), int(msg.height))
        same = self.camera is not None and (
            list(self.camera.focal_length) == list(camera.focal_length)
            and list(self.camera.principal_point) == list(camera.principal_point)
        )
        if same and self.intrinsics_source != "camera.* fallback":
            return
        first = self.intrinsics_source == "camera.* fallback"
        if first:
            self.get_logger().info(
                f"intrinsics from the CameraInfo on {topic}: {_describe(camera)}"
            )
        else:
            self.get_logger().warning(
                f"the CameraInfo on {topic} changed K: {_describe(self.camera)} -> "
                f"{_describe(camera)} (two publishers on one topic?)",
                throttle_duration_sec=WARNING_THROTTLE_S,
            )
        self.intrinsics_source = f"CameraInfo on {topic}"
        self.camera = camera
        for face in self._face_tracks():
            face.step.set_camera(camera)
            if first and not same:  # its pose was estimated with other intrinsics
                face.tracker.reset()
            if self.source != "hri" and self.image_size is not None:
                face.step.image_size = self.image_size

    # -- ROS4HRI output ----------------------------------------------------------------------
    def _publish_tracked(self) -> None:
        """``<faces_namespace>/tracked``: the faces with a pose."""
        if self.tracked_pub is None:
            return
        ids = sorted(
            f.face_id
            for f in self._face_tracks()
            if f.tracker.filter is not None and bool(f.tracker.filter.initialized)
        )
        msg = IdsList(ids=ids)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.tracked_pub.publish(msg)
        self._tracked_sent = ids

    def _deactivate(self) -> None:
        """The base's, and the messages queued for a frame (their faces are gone)."""
        super()._deactivate()
        self.landmark_subscriptions = {}
        self.tracked_pub = self.tf = self._tracked_sent = self._flush_guard = None
        self._pending = []

    def _retire(self, face_id: str, face: FaceTrack, why: str) -> None:
        super()._retire(face_id, face, why)
        self._publish_tracked()

    @staticmethod
    def _startup_error(err: Exception) -> StartupError:
        return StartupError(
            "invalid pose parameters (face_model.*, camera.*, dataset, user): "
            + " ".join(str(err).split())
        )

    def _new_step(self, face_id: str) -> HeadPoseStep:
        step = HeadPoseStep(
            self.settings, self.face_model_m, self.camera, f"face_{face_id}", face_id=face_id
        )
        if self.source != "hri":
            step.image_size = self.image_size
        return step

    def _hri_topic(self) -> str:
        """The FacialLandmarks output: a 70-point face model, rigid_head_2d, hri_msgs."""
        s = self.settings
        with_hri = (
            FacialLandmarks is not None
            and s.model == "rigid_head_2d"
            and self.face_model_m is not None
            and self.face_model_m.shape[0] == N_HRI_LANDMARKS
        )
        return s.hri.landmarks_topic if with_hri else ""

    def _published(self, face: FaceTrack, result) -> None:
        """A face with its first pose joins ``<faces_namespace>/tracked`` at once."""
        if (
            result.has_pose
            and self.tracked_pub is not None
            and face.face_id not in (self._tracked_sent or ())
        ):
            self._publish_tracked()

    def _product_values(self) -> dict[str, str]:
        """``enrolling``, ``numerical_resets``, and each face's roll/yaw/pitch (deg, UPNA
        R = Rz(roll)·Ry(yaw)·Rx(pitch))."""
        values = {
            "enrolling": str(sum(f.tracker.counts.enrolling for f in self._face_tracks())),
            "numerical_resets": str(self.numerical_resets),
        }
        if self.settings.model == "rigid_head_2d":
            values["intrinsics"] = f"{self.intrinsics_source}: {_describe(self.camera)}"
        for face in self._face_tracks():
            pose_filter = face.tracker.filter
            if pose_filter is not None and pose_filter.initialized:
                roll, yaw, pitch = pose_filter.upna_angles_deg()
                values[f"face_{face.face_id}_roll_yaw_pitch_deg"] = (
                    f"{roll:.3f} {yaw:.3f} {pitch:.3f}"
                )
        return values


def _describe(camera) -> str:
    """``fx 1010.0 fy 1010.0 c (640.0, 360.0) px`` of a CameraParameters."""
    (fx, fy), (cx, cy) = camera.focal_length, camera.principal_point
    return f"fx {fx:.1f} fy {fy:.1f} c ({cx:.1f}, {cy:.1f}) px"


def main(args: Sequence[str] | None = None) -> None:
    """``head_pose_node``."""
    sys.exit(run_node(lambda: HeadPoseNode(), args))
