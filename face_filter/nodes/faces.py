"""The filter nodes' per-face publishers and /tf (the face modes: :mod:`face_filter.nodes.base`).

Every publisher takes a step's output bytes (``pipeline.step.Output``) as they are (rclpy's
serialized publish). A face's publishers are made from its step's ``outputs()``: a relative
topic is the face's (``landmarks/filtered`` for ``face_id_source`` none,
``<faces_namespace>/<id>/landmarks/filtered`` for the others; the FacialLandmarks topic always
under the namespace), an absolute one (``/tf``) the node's own.

With ``broadcast_tf`` the pose node sends each frame's REP-155 frames (``face_<id>``,
``gaze_<id>``) on /tf as one tf2_msgs/TFMessage with tf2_ros.TransformBroadcaster's QoS
(reliable, keep last 100, volatile) when tf2_msgs imports (a native install, or ``make venv``
which builds it), else not at all (logged).
"""

from __future__ import annotations

import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from face_filter.core.faces import face_topic

try:  # tf2_msgs: a native install, or built into the venv from interfaces/
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None

FACIAL_LANDMARKS = "hri_msgs/msg/FacialLandmarks"

#: tf2_ros.TransformBroadcaster's publisher QoS on /tf.
TF_QOS = QoSProfile(
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)


def message_class(type_name: str):
    """The rclpy message class of ``pkg/msg/Type``."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class FaceOutputs(dict):
    """One face's publishers by the step's output topic (module docstring)."""

    def destroy(self, node) -> None:
        for publisher in self.values():
            node.destroy_publisher(publisher)
        self.clear()

    def wanted(self) -> set[str]:
        """The output topics with a subscriber."""
        return {topic for topic, pub in self.items() if pub.get_subscription_count() > 0}


def output_names(source: str, prefix: str, face_id: str) -> tuple[str, str, str]:
    """Topic names of landmarks/filtered, head_pose and head_pose/transform for one face (module
    docstring)."""
    return tuple(
        face_output_topic(source, prefix, face_id, name)
        for name in ("landmarks/filtered", "head_pose", "head_pose/transform")
    )


def face_output_topic(source: str, prefix: str, face_id: str, name: str, hri: bool = False) -> str:
    """The topic a face publishes its output ``name`` on (module docstring); ``hri`` for the
    FacialLandmarks one, under the namespace in every mode."""
    return name if source == "none" and not hri else face_topic(prefix, face_id, name)


def create_outputs(
    node, outputs: dict[str, str], source: str, prefix: str, face_id: str, qos, hri_topic: str = ""
) -> FaceOutputs:
    """The publishers of one face for the relative topics of ``outputs`` (``{topic: type}``, a
    step's ``outputs()``); ``hri_topic`` names the FacialLandmarks output ('' = none)."""
    publishers = FaceOutputs()
    for name, type_name in outputs.items():
        if name.startswith("/") or (type_name == FACIAL_LANDMARKS and name != hri_topic):
            continue
        topic = face_output_topic(source, prefix, face_id, name, hri=name == hri_topic)
        publishers[name] = node.create_publisher(message_class(type_name), topic, qos)
    return publishers


def tf_publisher(node, wanted: bool):
    """If ``wanted``: a /tf publisher of TFMessage with :data:`TF_QOS` when tf2_msgs imports,
    else None (logged)."""
    if not wanted:
        return None
    if TFMessage is not None:
        return node.create_publisher(TFMessage, "/tf", TF_QOS)
    node.get_logger().info(
        "tf2_msgs is not importable: head_pose/transform is published as a topic only, not on /tf"
    )
    return None
