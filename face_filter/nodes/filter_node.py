"""The landmark filter nodes: ``landmarks/measured`` → tracker → ``landmarks/filtered``.

``filter_node`` takes ``filter_type`` (default ``ekf``; ``ekf``, ``ukf``, ``hybrid``,
``one_euro``); ``ekf_node`` and ``ukf_node`` are the same node with it preset (any other value is
a start-up error). The parameters are the rows of
:func:`face_filter.pipeline.landmarks.landmark_params`; they become
:class:`~face_filter.pipeline.landmarks.LandmarkSettings` once, and each face's messages go
through a :class:`~face_filter.pipeline.landmarks.LandmarkStep`, which ``face-filter replay``
also runs, so a replayed bag gives the bytes this node publishes. The node subscribes and
publishes serialized bytes (no rclpy message conversion) and takes the messages already queued
behind each callback (:func:`~face_filter.nodes.common.create_draining_subscription`). All filter
semantics (first message, occlusion, stale and jumping stamps) live in
:mod:`face_filter.core.tracker`.

- Output: PointCloud2 with x, y, z and the position variances ``var_x``, ``var_y``, ``var_z``
  (m², FLOAT32), header copied from the measurement it answers. Nothing is published for a
  dropped (stale) message. With ``fixed_lag_frames`` L (``coordinates`` ``image_depth``) the
  answer to a measurement is its fixed-lag smoothed estimate, published L measurements later
  (nothing for the first L after a start).
- Malformed messages, several faces, ``~/reset``, the frame check: :mod:`face_filter.nodes.base`.
- ``/diagnostics`` every ``diagnostics_period_s``: input rate, processing latency, counts, mean
  NIS, square-root fallbacks, and where the filter keeps them the gate's rejected / restarted
  landmark-updates and the hybrid's UKF steps, UKF fraction and switches; for one face
  ``filtered_subscribers`` (matched by our writer); level WARN when a message was rejected in
  the window.
- Noise, UKF, ``dt``, ``reset_jump_s``, ``max_gap_s``, ``hybrid.*`` and ``one_euro.*`` parameters
  change live; the rest (``gating.*``, ``robust.*``, ``adaptive.*`` too: they decide which filter
  object is built) are read-only.

The rigid-head pose models are not landmark models: ``model:=rigid_head_3d`` (or
``rigid_head_2d``) is a one-line start-up error pointing to ``head_pose_node``
(:mod:`face_filter.nodes.head_pose_node`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sensor_msgs.msg import PointCloud2

from face_filter.core.pose.models import POSE_MODEL_NAMES
from face_filter.core.robust.robust_filter import RobustFilter
from face_filter.nodes.base import FaceTrack, TrackingNode
from face_filter.nodes.common import StartupError, run_node
from face_filter.nodes.faces import FaceOutputs, output_names
from face_filter.pipeline.landmarks import (
    INPUT_TOPIC,
    LandmarkOutput,
    LandmarkStep,
    landmark_params,
    landmark_settings,
)


class FilterNode(TrackingNode):
    """The landmark filter node, one tracker per face (module docstring)."""

    STATUS_NAME = "landmark filter"
    input_topic = INPUT_TOPIC

    def __init__(
        self, preset_type: str | None = None, node_name: str = "filter_node", **node_kwargs
    ) -> None:
        self.preset_type = preset_type
        super().__init__(node_name, landmark_params(preset_type), **node_kwargs)

    def _read_params(self) -> dict:
        try:
            return super()._read_params()
        except StartupError:
            model = getattr(self, "_parameter_overrides", {}).get("model")
            if model is not None and model.value in POSE_MODEL_NAMES:
                raise StartupError(
                    f"invalid parameter 'model' = {model.value!r}: the rigid-head pose models "
                    f"run in head_pose_node (ros2 run face_filter head_pose_node --ros-args "
                    f"-p model:={model.value})"
                ) from None
            raise

    def _configure(self) -> None:
        super()._configure()
        kind = self.settings.filter_type
        model = self.settings.model
        if self.settings.image_depth is not None:
            model = f"image_depth ({model})"
        details = "" if kind == "one_euro" else f" / {model} / {self.settings.implementation}"
        wrapped = (
            " + gating/Huber/adaptive"
            if isinstance(self.first_step.tracker.filter, RobustFilter)
            else ""
        )
        self.get_logger().info(
            f"{kind}{details}{wrapped} filter on {self.settings.n_landmarks} landmarks, "
            f"faces: {self.source}"
        )

    @property
    def tracker_filter(self):
        faces = self._face_tracks()
        return faces[0].tracker.filter if faces else None

    def _settings(self, values: dict):
        return landmark_settings(values, self.preset_type)

    def _new_step(self, face_id: str) -> LandmarkStep:
        return LandmarkStep.build(self.settings)

    def _create_outputs(self, face_id: str) -> FaceOutputs:
        landmarks, _, _ = output_names(self.source, self.settings.faces.namespace, face_id)
        return FaceOutputs(self.create_publisher(PointCloud2, landmarks, self.qos))

    def _publish(self, face: FaceTrack, output: LandmarkOutput):
        if output.estimate is not None:
            face.outputs.landmarks.publish(output.estimate)
        return output.outcome


def main(args: Sequence[str] | None = None) -> None:
    """``filter_node``: the filter named by parameter ``filter_type``."""
    sys.exit(run_node(lambda: FilterNode(None, "filter_node"), args))


def main_ekf(args: Sequence[str] | None = None) -> None:
    """``ekf_node``: the filter node preset to the EKF."""
    sys.exit(run_node(lambda: FilterNode("ekf", "ekf_node"), args))


def main_ukf(args: Sequence[str] | None = None) -> None:
    """``ukf_node``: the filter node preset to the UKF."""
    sys.exit(run_node(lambda: FilterNode("ukf", "ukf_node"), args))
