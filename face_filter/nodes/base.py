"""What both filter nodes share: parameters → settings, faces, rejections, ``~/reset``, QoS,
/diagnostics, live parameter changes. A subclass names its product (parameter table, settings,
step per face, publishers).

Faces, ``face_id_source`` (read-only):

- ``none`` (default): one face, id ``face_id``. Input ``landmarks/measured``
  (``landmarks/measured_2d`` for ``rigid_head_2d``), outputs ``landmarks/filtered`` (and the pose
  node's ``head_pose``, ``head_pose/transform``) — relative names, remappable. The tracker never
  times out.
- ``frame_id``: one input topic as above; each message's face is the ``face_<id>`` of its
  ``header.frame_id`` (``face_<id>`` or ``<camera frame>/face_<id>``; any other frame is rejected
  as malformed). Outputs carry the camera frame (the part before ``/face_<id>``, or
  ``camera_frame_id`` when the frame names only the face).
- ``namespace`` (ROS4HRI): every ``face_discovery_period_s`` the node lists the graph's topics and
  subscribes to each ``<faces_namespace>/<id>/<input topic>`` it has not yet; it unsubscribes when
  the topic has no publisher left.

In both multi-face modes a face's step (tracker) and publishers are created at its first message
and dropped after ``face_timeout_s`` without one (``faces_dropped`` in /diagnostics); at most
``max_faces`` are held (a message of a further new face is rejected and counted); the outputs are
``<faces_namespace>/<id>/<output>``. Face handling lives in this class only (:meth:`_face_of`,
:meth:`_discover_faces`, :meth:`_expire_faces`).

Rejections: a malformed message (``pipeline.common.decode_points``: layout, count, padding, a
coordinate beyond ``max_abs_coordinate_m``; a frame other than the measurements' with
``frame_check`` reject; a face beyond ``max_faces``) is rejected with a throttled warning, counted
and leaves the state unchanged; ``frame_check`` warn accepts it with a throttled warning and counts
it as ``frame_mismatches``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger

from face_filter.core.faces import (
    FaceRegistry,
    TooManyFacesError,
    face_from_frame_id,
    face_from_topic,
)
from face_filter.core.tracker import TrackerCounts, TrackOutcome
from face_filter.io.pointcloud import MalformedCloudError
from face_filter.io.pointcloud_cdr import CdrPointCloud2, parse_pointcloud2
from face_filter.nodes.common import (
    FILTERED_SUBSCRIBERS_KEY,
    StartupError,
    create_draining_subscription,
    landmark_qos,
)
from face_filter.nodes.faces import FaceOutputs, create_outputs
from face_filter.nodes.lifecycle import ManagedNode
from face_filter.pipeline.parameters import SettingsError
from face_filter.pipeline.profiles import ProfileChoice, profile_for, with_profile_defaults
from face_filter.pipeline.step import Step, StepResult

WARNING_THROTTLE_S = 5.0


@dataclass
class DiagnosticWindow:
    """What happened since the last /diagnostics message."""

    started_s: float = field(default_factory=time.monotonic)
    received: int = 0
    rejected: int = 0
    latency_sum_s: float = 0.0
    latency_max_s: float = 0.0
    processed: int = 0
    nis_sum: float = 0.0
    nis_count: int = 0

    def add_processed(self, latency_s: float, outcome: TrackOutcome) -> None:
        """Record one processed message: its latency and its NIS values (NaN = no update)."""
        self.processed += 1
        self.latency_sum_s += latency_s
        self.latency_max_s = max(self.latency_max_s, latency_s)
        if outcome.nis is not None:
            finite = outcome.nis[np.isfinite(outcome.nis)]
            self.nis_sum += float(finite.sum())
            self.nis_count += finite.size

    def values(self) -> dict[str, str]:
        """The window's key/values for the DiagnosticStatus."""
        elapsed_s = max(time.monotonic() - self.started_s, 1e-9)
        return {
            "window_s": f"{elapsed_s:.3f}",
            "input_rate_hz": f"{self.received / elapsed_s:.3f}",
            "latency_mean_ms": _ms(self.latency_sum_s / self.processed)
            if self.processed
            else "nan",
            "latency_max_ms": _ms(self.latency_max_s) if self.processed else "nan",
            "rejected_in_window": str(self.rejected),
            "mean_nis": repr(self.nis_sum / self.nis_count) if self.nis_count else "nan",
        }


def _ms(seconds: float) -> str:
    return f"{1000.0 * seconds:.4f}"


@dataclass
class FaceTrack:
    """One face: its step (tracker inside) and its publishers (by the step's output topic)."""

    face_id: str
    step: Step
    outputs: FaceOutputs

    @property
    def tracker(self):
        return self.step.tracker


class TrackingNode(ManagedNode):
    """Base of the filter nodes (module docstring), a managed node
    (:mod:`face_filter.nodes.lifecycle`): configure builds the settings, the face model and the
    first face's step; activate the publishers, the input subscription (or the topic discovery),
    the timers and ``~/reset``; deactivate forgets the faces of the multi-face modes (their counts
    stay in the totals; the one face of ``none`` keeps its step). Subclasses set ``STATUS_NAME``
    and implement :meth:`_settings` and :meth:`_new_step`; the node drives the step through
    :class:`~face_filter.pipeline.step.Step` only: each output of a
    :class:`~face_filter.pipeline.step.StepResult` goes, as bytes, to the face's publisher of its
    topic (made from the step's ``outputs()``) or to the node's (:attr:`node_outputs`)."""

    STATUS_NAME = "filter"
    PRODUCT = "landmarks"  # pipeline.profiles product whose profile values apply

    def __init__(self, node_name: str, table, **node_kwargs) -> None:
        self.settings = None
        self.single: FaceTrack | None = None
        self.faces = None
        self.node_outputs: dict[str, object] = {}  # absolute output topics (/tf) -> publisher
        self.numerical_resets = 0
        super().__init__(node_name, table, **node_kwargs)
        self.add_on_set_parameters_callback(self._validate_changes)
        self.add_post_set_parameters_callback(self._apply_changes)

    def _table(self, table) -> tuple:
        """The table with the defaults of the ``profile`` in force (:meth:`_choose_profile`),
        chosen once, at construction: it decides what is declared."""
        self.profile = self._checked(lambda: self._choose_profile(table))
        return with_profile_defaults(table, self.profile.name, self.PRODUCT)

    def _configure(self) -> None:
        self.settings = self._checked(lambda: self._settings(self.params))
        self.get_logger().info(self.profile.log_line)  # after the checks: an error is one line
        faces = self.settings.faces
        self.source = faces.source
        self._prepare()
        self.first_step = self._checked(lambda: self._new_step(faces.face_id))
        self.received = 0
        self.rejected = 0
        self.frame_mismatches = 0
        self.last_rejection = ""
        node = self.settings.node
        self.qos = landmark_qos(node.qos_reliability, node.qos_depth)
        self.faces = FaceRegistry(self._new_face, faces.timeout_s, faces.max_faces)
        self.dropped_counts = TrackerCounts()

    def _activate(self) -> None:
        faces = self.settings.faces
        node = self.settings.node
        self.window = DiagnosticWindow()
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.face_subscriptions: dict[str, object] = {}
        if self.source == "none":
            outputs = self._create_outputs(faces.face_id, self.first_step)
            self.single = FaceTrack(faces.face_id, self.first_step, outputs)
        self._subscribe_inputs()
        if self.source != "none":
            self.create_timer(min(faces.timeout_s / 4, 0.25), self._expire_faces)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(node.diagnostics_period_s, self._publish_diagnostics)

    def _deactivate(self) -> None:
        for face_id in list(self.faces.entries):
            self._add_dropped_counts(self.faces.remove(face_id))
        self.single = None
        self.face_subscriptions = {}
        self.node_outputs = {}

    def _cleanup(self) -> None:
        self.settings = self.first_step = self.faces = None

    def _choose_profile(self, table) -> ProfileChoice:
        """The ``profile`` in force (``pipeline.profiles.choose_profile``) from the overrides
        given to this node (``-p``, ``--params-file``) and the table defaults: ``auto`` looks at
        the input topic after remapping, ``face_id_source``, ``faces_namespace`` and
        ``hri.input``."""
        given = {name: p.value for name, p in getattr(self, "_parameter_overrides", {}).items()}
        values = {row.name: given.get(row.name, row.default) for row in table}
        topic = self._profile_input_topic(values)
        try:
            topic = self.resolve_topic_name(topic)
        except Exception:  # noqa: BLE001 - an unresolvable name is the subscription's error
            pass
        return profile_for(values, topic)

    def _profile_input_topic(self, values: dict) -> str:
        """The (relative) input topic for the values about to be declared."""
        return self.input_topic

    def _subscribe_inputs(self) -> None:
        """The input subscription (``none``, ``frame_id``) or the topic discovery
        (``namespace``); the pose node's ``hri.input`` replaces it."""
        if self.source != "namespace":
            create_draining_subscription(
                self,
                PointCloud2,
                self.input_topic,
                lambda cdr: self._handle_measurement(cdr, None),
                self.qos,
                raw=True,
            )
        else:
            self.create_timer(self.settings.faces.discovery_period_s, self._discover_faces)

    def _now_ns(self) -> int:
        """The node clock's time (ROS time: /clock under use_sim_time), ns: what the face
        timeout counts in."""
        return self.get_clock().now().nanoseconds

    # -- the product (subclasses) -------------------------------------------------------------
    input_topic = "landmarks/measured"

    def _settings(self, values: dict):
        raise NotImplementedError

    def _prepare(self) -> None:
        """Start-up work after the settings (the pose node reads its files here)."""

    def _new_step(self, face_id: str) -> Step:
        raise NotImplementedError

    def _hri_topic(self) -> str:
        """The step's FacialLandmarks output topic this node publishes ('' = none)."""
        return ""

    def _create_outputs(self, face_id: str, step: Step) -> FaceOutputs:
        """The face's publishers for the step's relative output topics."""
        return create_outputs(
            self,
            step.outputs(),
            self.source,
            self.settings.faces.namespace,
            face_id,
            self.qos,
            self._hri_topic(),
        )

    def _published(self, face: FaceTrack, result: StepResult) -> None:
        """After a result's outputs went out (the pose node's tracked list)."""

    def _product_values(self) -> dict[str, str]:
        return {}

    # -- settings ---------------------------------------------------------------------------------
    @staticmethod
    def _checked(build):
        """``build()``, a StartupError (its one line) for a SettingsError or ValueError."""
        try:
            return build()
        except (SettingsError, ValueError, OSError) as err:
            raise StartupError(" ".join(str(err).split())) from None

    @property
    def config(self):
        return self.settings.config

    @property
    def tracker(self):
        """The tracker of the one face (``face_id_source`` none), else None."""
        return None if self.single is None else self.single.tracker

    @property
    def estimate_pub(self):
        """``landmarks/filtered`` of the one face (``face_id_source`` none), else None."""
        return None if self.single is None else self.single.outputs.get("landmarks/filtered")

    def _validate_changes(self, params: list[Parameter]) -> SetParametersResult:
        """on_set callback: accept a change only if the resulting settings are valid (while
        unconfigured, rclpy's descriptor checks only: configure reads the values)."""
        if self.settings is None:
            return SetParametersResult(successful=True)
        try:
            self.settings.changed({p.name: p.value for p in params})
        except SettingsError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_changes(self, params: list[Parameter]) -> None:
        """post_set callback: the new settings into every face's step (and new faces')."""
        if self.settings is None:
            return
        changes = {p.name: p.value for p in params}
        self.settings = self.settings.changed(changes)
        self.params.update(changes)
        for face in self._face_tracks():
            face.step.update_settings(self.settings)

    # -- faces ------------------------------------------------------------------------------------
    def _new_face(self, face_id: str) -> FaceTrack:
        """FaceRegistry factory: a step and publishers for a face seen for the first time;
        MalformedCloudError for an id that cannot be a topic name token (``7``: ROS names must not
        start a token with a digit), so the message is rejected, not the node stopped."""
        if face_id[:1].isdigit():
            raise MalformedCloudError(
                f"face id {face_id!r} starts with a digit: no ROS topic "
                f"{self.settings.faces.namespace}/{face_id}/... can carry it"
            )
        self.get_logger().info(f"face {face_id!r} appeared")
        step = self._new_step(face_id)
        return FaceTrack(face_id, step, self._create_outputs(face_id, step))

    def _face_tracks(self) -> list[FaceTrack]:
        if self.single is not None:
            return [self.single]
        return [] if self.faces is None else list(self.faces.entries.values())

    def _expire_faces(self) -> None:
        """Drop the faces not heard from for ``face_timeout_s`` (their counts stay in the
        totals)."""
        for face_id, face in self.faces.expire(self._now_ns()):
            self._retire(
                face_id, face, f"after {self.settings.faces.timeout_s} s without messages"
            )

    def _retire(self, face_id: str, face: FaceTrack, why: str) -> None:
        """A face the registry let go: its counts into the totals, its publishers destroyed."""
        self._add_dropped_counts(face)
        face.outputs.destroy(self)
        self.get_logger().info(f"face {face_id!r} dropped {why}")

    def _add_dropped_counts(self, face: FaceTrack) -> None:
        """A face's counts into the totals of the dropped faces."""
        for name, value in vars(face.tracker.counts).items():
            setattr(self.dropped_counts, name, getattr(self.dropped_counts, name) + value)

    def _discover_faces(self) -> None:
        """namespace mode: subscribe to new ``<faces_namespace>/<id>/<input>`` topics, unsubscribe
        from those with no publisher left."""
        prefix = self.settings.faces.namespace
        for topic, _ in self.get_topic_names_and_types():
            face_id = face_from_topic(topic, prefix, self.input_topic)
            if (
                face_id is not None
                and face_id not in self.face_subscriptions
                and self.count_publishers(topic)
            ):
                self.face_subscriptions[face_id] = create_draining_subscription(
                    self,
                    PointCloud2,
                    topic,
                    lambda cdr, face_id=face_id: self._handle_measurement(cdr, face_id),
                    self.qos,
                    raw=True,
                )
        for face_id, subscription in list(self.face_subscriptions.items()):
            if not self.count_publishers(subscription.topic_name):
                self.destroy_subscription(self.face_subscriptions.pop(face_id))

    def _face_of(
        self, msg: CdrPointCloud2, face_id: str | None
    ) -> tuple[FaceTrack, CdrPointCloud2]:
        """The message's face (module docstring) and the message, whose frame is the camera frame
        in frame_id mode. MalformedCloudError if the frame names no face."""
        if self.single is not None:
            return self.single, msg
        if face_id is None:
            parsed = face_from_frame_id(msg.header.frame_id)
            if parsed is None:
                raise MalformedCloudError(
                    f"header.frame_id {msg.header.frame_id!r} names no face "
                    "(expected face_<id> or <camera frame>/face_<id>)"
                )
            face_id, camera_frame = parsed
            msg = msg._replace(
                header=msg.header._replace(
                    frame_id=camera_frame or self.settings.faces.camera_frame_id
                )
            )
        return self.faces.seen(face_id, self._now_ns()), msg

    # -- messages ---------------------------------------------------------------------------------
    def _handle_measurement(self, cdr: bytes, face_id: str | None) -> None:
        """Parse one cloud, find its face, run :meth:`_run_step` on it (a malformed cloud or a face
        beyond max_faces is rejected here) and hand the result to :meth:`_accept`."""
        start_s = time.perf_counter()
        self.received += 1
        self.window.received += 1
        try:
            face, msg = self._face_of(parse_pointcloud2(cdr), face_id)
            result = self._run_step(face, msg)
        except (MalformedCloudError, TooManyFacesError) as err:
            self._reject(str(err))
            return
        self._accept(face, result, start_s)

    def _run_step(self, face: FaceTrack, msg):
        """The face's step on one parsed measurement: its whole result (a node may only decode)."""
        return face.step.process(msg)

    def _accept(self, face: FaceTrack, result, start_s: float) -> None:
        self._publish_output(face, result, start_s)

    def _publish_output(self, face: FaceTrack, result: StepResult, start_s: float) -> None:
        """Publish one step result's outputs, each on its topic's publisher, and count it: a
        frame mismatch and a numerical failure warned (throttled), the latency since ``start_s``
        into the window."""
        if result.frame_mismatch:
            self.frame_mismatches += 1
            self.get_logger().warning(
                f"{result.frame_mismatch} ({self.frame_mismatches} so far)",
                throttle_duration_sec=WARNING_THROTTLE_S,
            )
        if result.numerical_failure:
            self.numerical_resets += 1
            self.get_logger().warning(
                f"face {face.face_id!r}: {self.STATUS_NAME} failed numerically "
                f"({result.numerical_failure}); reset",
                throttle_duration_sec=WARNING_THROTTLE_S,
            )
        for output in result.outputs:
            publisher = face.outputs.get(output.topic) or self.node_outputs.get(output.topic)
            if publisher is not None:
                publisher.publish(output.payload)
        self._published(face, result)
        if result.outcome is not None:
            self.window.add_processed(time.perf_counter() - start_s, result.outcome)

    def _reject(self, reason: str) -> None:
        """Count a malformed message (or one of a face beyond max_faces) and warn (throttled)."""
        self.rejected += 1
        self.window.rejected += 1
        self.last_rejection = reason
        self.get_logger().warning(
            f"rejected malformed message ({self.rejected} so far): {reason}",
            throttle_duration_sec=WARNING_THROTTLE_S,
        )

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``~/reset``: forget every face's state; the next message of each initialises it."""
        for face in self._face_tracks():
            face.tracker.reset()
        self.get_logger().info("filter reset by ~/reset")
        response.success = True
        response.message = "filter state cleared; the next message initialises it"
        return response

    # -- diagnostics ------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        """One DiagnosticStatus for this filter; starts a new window."""
        window, self.window = self.window, DiagnosticWindow()
        status = DiagnosticStatus(
            name=f"{self.get_fully_qualified_name()}: {self.STATUS_NAME}",
            hardware_id="face_filter",
        )
        if window.rejected:
            status.level = DiagnosticStatus.WARN
            status.message = (
                f"{window.rejected} malformed message(s) rejected: {self.last_rejection}"
            )
        else:
            status.level = DiagnosticStatus.OK
            status.message = "ok"
        values = {
            **window.values(),
            **self._totals(),
            **self._face_values(),
            **self._product_values(),
            **self._listener_values(),
        }
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def _landmark_trackers(self):
        """Every built ``LandmarkTracker`` (an enrolling face has none yet)."""
        for face in self._face_tracks():
            tracker = face.step.landmark_tracker()
            if tracker is not None:
                yield tracker

    def _totals(self) -> dict[str, str]:
        """Counts since start (over every face, dropped ones included) and the filter's
        identity."""
        counts = TrackerCounts(**vars(self.dropped_counts))
        for face in self._face_tracks():
            for name, value in vars(face.tracker.counts).items():
                setattr(counts, name, getattr(counts, name) + value)
        return {
            "received": str(self.received),
            "updated": str(counts.updated),
            "initialized": str(counts.initialized),
            "reset": str(counts.reset),
            "gap_reset": str(counts.gap_reset),
            "dropped_stale": str(counts.dropped_stale),
            "rejected": str(self.rejected),
            "frame_mismatches": str(self.frame_mismatches),
            "sqrt_fallbacks": str(sum(t.filter.sqrt_fallbacks for t in self._landmark_trackers())),
            **self._filter_counters(),
            "filter_type": self.settings.filter_type,
            "model": self.settings.model,
            "implementation": self.settings.implementation,
        }

    def _filter_counters(self) -> dict[str, str]:
        """The one face's step counters; with several faces, the integer ones summed."""
        per_face = [face.step.counters() for face in self._face_tracks()]
        if self.single is not None:
            return per_face[0] if per_face else {}
        summed: dict[str, int] = {}
        for counters in per_face:
            for key, value in counters.items():
                if value.isdigit():
                    summed[key] = summed.get(key, 0) + int(value)
        return {key: str(value) for key, value in summed.items()}

    def _listener_values(self) -> dict[str, str]:
        """One face: ``filtered_subscribers``, the subscriptions our ``landmarks/filtered`` writer
        has matched. A subscriber's own count of publishers can say 1 before this does (each side
        discovers the other on its own), and whatever is published before reaches it never."""
        publisher = self.estimate_pub
        return (
            {}
            if publisher is None
            else {FILTERED_SUBSCRIBERS_KEY: str(publisher.get_subscription_count())}
        )

    def _face_values(self) -> dict[str, str]:
        """Several faces: face counts."""
        if self.source == "none":
            return {}
        return {
            "faces_active": str(len(self.faces.entries)),
            "faces_created": str(self.faces.created),
            "faces_dropped": str(self.faces.dropped),
        }
