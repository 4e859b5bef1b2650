"""``face-filter replay``: a filter node run offline over a recorded bag.

Each measurement message goes through the step the node runs for it
(:class:`face_filter.pipeline.landmark_step.LandmarkStep`, or for ``head_pose_node``
:class:`face_filter.pipeline.head_pose.HeadPoseStep`), driven through the one step interface
(:class:`face_filter.pipeline.step.Step`): each output written is the step's bytes on the bag
topic of its output topic (``landmarks/filtered`` on ``--output-topic``, a head pose's
``head_pose`` and ``head_pose/transform`` on ``/head_pose`` and ``/head_pose/transform``), with
settings built by the same table and builder
(:func:`~face_filter.pipeline.landmarks.landmark_settings`,
:func:`~face_filter.pipeline.head_pose.head_pose_settings`), so the estimates are what
``ekf_node``/``ukf_node``/``filter_node``/``head_pose_node`` would publish for the same input,
for every ``filter_type``. The output bag holds every input message as raw bytes plus the
estimates, each logged at its measurement's log time.

Parameter files are read by rcl itself
(:func:`face_filter.pipeline.params_files.read_params_files`: a private rclpy context with
``--params-file``), so replay gets what the node of that name gets. Like the node, replay ignores
parameters the node does not declare, and warns in one line about them and about a file with no
entry for the node (a misspelt node-name key).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from face_filter.core.pose.models import POSE_MODEL_NAMES
from face_filter.core.tracker import TrackerCounts
from face_filter.io.bag import (
    BagError,
    Rosbag2Writer,
    bag_topic_info,
    iter_bag_messages,
    offered_qos_yaml,
)
from face_filter.io.pointcloud import MalformedCloudError
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.outputs import new_folder
from face_filter.pipeline.head_pose import (
    INPUT_TOPICS,
    HeadPoseSettings,
    HeadPoseStep,
    head_pose_params,
    head_pose_settings,
)
from face_filter.pipeline.landmark_step import LandmarkStep
from face_filter.pipeline.landmarks import (
    INPUT_TOPIC,
    LandmarkSettings,
    landmark_params,
    landmark_settings,
)
from face_filter.pipeline.parameters import SettingsError, undeclared
from face_filter.pipeline.params_files import file_has_entry_for, read_params_files
from face_filter.pipeline.profiles import ProfileChoice, apply_profile, profile_for
from face_filter.pipeline.step import Step
from face_filter.tools.bag_analysis import CLOUD_TYPE, absolute_topic

DEFAULT_FILTERED_TOPIC = "/landmarks/filtered"
PRESET_EXECUTABLES = ("ekf", "ukf")  # ekf_node, ukf_node
HEAD_POSE_NODE = "head_pose_node"
#: The bag topic of each step output replay writes (the landmarks' is ``--output-topic``).
BAG_TOPICS = {"head_pose": "/head_pose", "head_pose/transform": "/head_pose/transform"}
LANDMARKS_OUTPUT = "landmarks/filtered"


@dataclass(frozen=True)
class Product:
    """A node's product as replay builds it: its parameter table and settings builder (both
    given the preset ``filter_type``, None for none) and its step class (``build(settings,
    camera)``)."""

    name: str
    params: Callable[[str | None], tuple]
    settings: Callable[[Mapping[str, Any], str | None], Any]
    step: type


PRODUCTS = {
    "landmarks": Product("landmarks", landmark_params, landmark_settings, LandmarkStep),
    "head_pose": Product(
        "head_pose",
        lambda preset: head_pose_params(),
        lambda values, preset: head_pose_settings(values),
        HeadPoseStep,
    ),
}


def default_node_name(filter_kind: str) -> str:
    """The executable's node name: ``ekf_node``, ``ukf_node``, else ``filter_node`` (the one
    landmark node that runs ``hybrid`` and ``one_euro``)."""
    return f"{filter_kind}_node" if filter_kind in PRESET_EXECUTABLES else "filter_node"


def _warn_on_stderr(text: str) -> None:
    print(f"face-filter replay: warning: {text}", file=sys.stderr)


def read_params_file(
    path: Path | None,
    node_name: str,
    warn: Callable[[str], None] | None = _warn_on_stderr,
    rules: Sequence[str] = (),
) -> dict[str, Any]:
    """``{name: value}`` that the node ``node_name`` gets from ``path`` (None: no file) and the
    ``-p NAME:=VALUE`` ``rules`` (read by rcl, as on the node's command line); ``warn`` gets one
    line if the file has no entry for it."""
    fqn = absolute_topic(node_name)
    if path is None and not rules:
        return {}
    if path is not None and warn is not None and not file_has_entry_for(path, fqn):
        warn(f"parameter file {path} has no entry for {fqn} (nor /**): a misspelt node-name key?")
    return read_params_files([] if path is None else [path], fqn, rules)


@dataclass(frozen=True)
class ReplaySettings:
    """What the node would run with: its product (:data:`PRODUCTS`), settings and node name."""

    settings: LandmarkSettings | HeadPoseSettings
    node_name: str
    profile: ProfileChoice = ProfileChoice("paper", "set")
    product: str = "landmarks"

    @property
    def pose_model(self) -> bool:
        """True for the rigid-head models (``head_pose_node``)."""
        return self.product == "head_pose"

    @property
    def filter_type(self) -> str:
        return self.settings.filter_type

    @property
    def config(self):
        return self.settings.config

    @property
    def model_summary(self) -> str:
        """The filter's own model for the summary line: One Euro's cutoffs, else the motion
        model (a One Euro filter has no Kalman model)."""
        if self.filter_type == "one_euro":
            e = self.settings.one_euro
            scaled = ", per face size" if e.scale_by_face_size else ""
            return f"low-pass, min_cutoff {e.min_cutoff_hz:g} Hz, beta {e.beta:g}{scaled}"
        if self.product == "landmarks" and self.settings.image_depth is not None:
            return "image_depth, constant_velocity"
        return self.config.model

    @property
    def parameters(self) -> Mapping[str, Any]:
        return self.settings.parameters

    def make_step(self, camera=None) -> Step:
        """The step the node builds for its one face (a pose model's face model and camera are
        read from their files now, ValueError naming the file); ``camera`` (rigid_head_2d: the
        bag's CameraInfo intrinsics) replaces the parameters' camera."""
        return PRODUCTS[self.product].step.build(self.settings, camera)

    @property
    def camera_from_parameters(self) -> bool:
        """rigid_head_2d with intrinsics the user gave (``camera.*``, ``camera.path``,
        ``dataset``): the bag's CameraInfo is not used."""
        s = self.settings
        return bool(s.camera.fx > 0 or s.camera.path or s.face_model.dataset)

    @property
    def default_measured_topic(self) -> str:
        return f"/{self.settings.input_topic}"

    @property
    def implementation(self) -> str:
        return self.settings.implementation

    @property
    def n_landmarks(self) -> int:
        return self.settings.n_landmarks

    @property
    def qos_reliability(self) -> str:
        return self.settings.node.qos_reliability

    @property
    def qos_depth(self) -> int:
        return self.settings.node.qos_depth


def replay_settings(
    filter_kind: str,
    values: Mapping[str, Any],
    node_name: str,
    warn: Callable[[str], None] | None = _warn_on_stderr,
    measured_topic: str | None = None,
) -> ReplaySettings:
    """The settings the node ``node_name`` (``ekf_node``, ``ukf_node``, ``filter_node``,
    ``head_pose_node``) builds from the parameters ``values`` (e.g. :func:`read_params_file`'s),
    running ``filter_kind``; ValueError (one line naming the parameter) if it would not start.
    ``warn`` gets one line naming the parameters the node does not declare (ignored, as the node
    ignores them). The ``profile`` (``pipeline.profiles``) fills what ``values`` leave out;
    ``auto`` looks at ``measured_topic`` (None: the node's default input), as the node looks at
    its input topic: ``real_faces`` under /humans/faces (a ``face-filter detect`` bag)."""
    values = dict(values or {})
    pose = node_name.rsplit("/", 1)[-1] == HEAD_POSE_NODE or (
        values.get("model") in POSE_MODEL_NAMES
    )
    preset = filter_kind if filter_kind in PRESET_EXECUTABLES and not pose else None
    if preset is None:  # no preset: --filter is the filter_type unless the file sets one
        values.setdefault("filter_type", filter_kind)
    product = PRODUCTS["head_pose" if pose else "landmarks"]
    table = product.params(preset)
    unknown = undeclared(table, values)
    if unknown and warn is not None:
        warn(f"ignored parameter(s) {', '.join(unknown)}: {node_name} does not declare them")
    default_input = INPUT_TOPICS.get(values.get("model"), INPUT_TOPIC) if pose else INPUT_TOPIC
    try:
        profile = profile_for(values, absolute_topic(measured_topic or default_input))
        values = apply_profile(values, profile.name, product.name, table)
        settings = product.settings(values, preset)
    except SettingsError as err:
        raise ValueError(str(err)) from None
    if settings.filter_type != filter_kind:
        raise ValueError(
            f"invalid parameter 'filter_type' = {settings.filter_type!r}: "
            f"replay --filter {filter_kind} runs {filter_kind!r}"
        )
    if settings.faces.source != "none":
        raise ValueError(
            f"replay runs one face: face_id_source must be 'none', got {settings.faces.source!r}"
        )
    return ReplaySettings(settings, node_name, profile, product.name)


# --- the replay ---------------------------------------------------------------------------------


@dataclass
class ReplayResult:
    """Counts of one replay."""

    measurements: int
    estimates: int
    rejected: int
    copied: int
    tracker_counts: TrackerCounts
    first_rejection: str = ""


def replay_bag(
    bag: Path,
    out: Path,
    settings: ReplaySettings,
    measured_topic: str | None = None,
    filtered_topic: str = DEFAULT_FILTERED_TOPIC,
    progress: Callable[[int, int], None] | None = None,
    warn: Callable[[str], None] | None = _warn_on_stderr,
) -> ReplayResult:
    """Filter ``measured_topic`` of ``bag`` (default ``/landmarks/measured``,
    ``/landmarks/measured_2d`` for ``rigid_head_2d``) into a new rosbag2 folder ``out`` (module
    docstring); the pose models also write :data:`BAG_TOPICS`. ``out`` appears whole or not at
    all (``outputs.new_folder``). ``progress(read, total)`` is called at the start, every 256
    messages and at the end. ``rigid_head_2d`` takes the intrinsics of the bag's first
    CameraInfo unless the parameters give a camera; ``warn`` says when the bag has none."""
    if out.exists():
        raise FileExistsError(f"{out} exists; replay writes a new rosbag2 folder")
    topics = bag_topic_info(bag)
    measured = absolute_topic(measured_topic or settings.default_measured_topic)
    _check_topics(topics, measured, [])
    step = settings.make_step(_bag_camera(bag, topics, settings, warn))
    outputs = _bag_outputs(step, absolute_topic(filtered_topic))
    _check_topics(topics, measured, [name for name, _ in outputs.values()])
    result = ReplayResult(0, 0, 0, 0, step.tracker.counts)
    total = sum(info.message_count for info in topics.values())
    if progress:
        progress(0, total)
    with new_folder(out) as folder, Rosbag2Writer(folder) as writer:
        for name, info in topics.items():
            writer.add_topic(
                name,
                info.type_name,
                info.serialization_format,
                info.offered_qos_profiles,
                info.schema,
                info.type_hash,
            )
        for name, type_name in outputs.values():
            writer.add_topic(
                name,
                type_name,
                offered_qos_profiles=offered_qos_yaml(
                    reliability=settings.qos_reliability, depth=settings.qos_depth
                ),
            )
        for read, message in enumerate(iter_bag_messages(bag), start=1):
            writer.write(message.topic, message.data, message.log_time_ns)
            result.copied += 1
            if message.topic == measured:
                for output in _step_one(step, message.data, result, outputs.keys()):
                    writer.write(outputs[output.topic][0], output.payload, message.log_time_ns)
            if progress and read % 256 == 0:
                progress(read, total)
    if progress:
        progress(result.copied, max(result.copied, total))
    result.tracker_counts = step.tracker.counts
    return result


CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


def _bag_camera(bag: Path, topics: dict, settings: ReplaySettings, warn):
    """rigid_head_2d's intrinsics from the first CameraInfo of the bag with a valid K (the topic
    ``/camera/camera_info`` first, as ``face-filter detect`` writes it), or None: the parameters'
    camera (given by the user, or with one ``warn`` line the synthetic database's)."""
    if settings.config.model != "rigid_head_2d":
        return None
    if settings.camera_from_parameters:
        return None
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo

    from face_filter.pipeline.hri import camera_from_info

    names = sorted(
        (name for name, info in topics.items() if info.type_name == CAMERA_INFO_TYPE),
        key=lambda name: (name != "/camera/camera_info", name),
    )
    for name in names:
        for message in iter_bag_messages(bag, topics=[name]):
            camera = camera_from_info(deserialize_message(message.data, CameraInfo))
            if camera is not None:
                return camera
    if warn is not None:
        warn(
            "rigid_head_2d: the bag has no CameraInfo with a valid K"
            + (f" (on {', '.join(names)})" if names else "")
            + ": using the camera parameters' defaults (the synthetic database's camera); "
            "pass -p camera.fx:=... camera.fy, camera.cx, camera.cy for this video"
        )
    return None


def _check_topics(topics: dict, measured: str, outputs: Sequence[str]) -> None:
    """The measured topic must be a PointCloud2 in the bag; the output topics must not be there."""
    if measured not in topics:
        raise BagError(
            f"topic {measured} is not in the bag (topics: {sorted(topics) or 'none'}); "
            f"pass --measured-topic"
        )
    if topics[measured].type_name != CLOUD_TYPE:
        raise BagError(f"topic {measured} is {topics[measured].type_name}, not {CLOUD_TYPE}")
    for name in outputs:
        if name in topics:
            raise BagError(
                f"the bag already has {name}; write the replay elsewhere with "
                f"--output-topic (e.g. {name}_replay)"
                if name == outputs[0]
                else f"the bag already has {name}, which a pose model's replay writes"
            )


def _bag_outputs(step: Step, filtered: str) -> dict[str, tuple[str, str]]:
    """``{step output topic: (bag topic, type)}`` of what replay writes: the landmarks on
    ``filtered``, the outputs of :data:`BAG_TOPICS` the step has (the node's other outputs, /tf
    and FacialLandmarks, are not replayed)."""
    produced = step.outputs()
    outputs = {LANDMARKS_OUTPUT: (filtered, produced[LANDMARKS_OUTPUT])}
    for topic, bag_topic in BAG_TOPICS.items():
        if topic in produced:
            outputs[topic] = (bag_topic, produced[topic])
    return outputs


def _step_one(step: Step, cdr: bytes, result: ReplayResult, wanted) -> tuple:
    """The step's outputs answering one measurement (what the node publishes), () when it was
    stale or rejected."""
    result.measurements += 1
    try:
        answer = step.process(parse_pointcloud2(cdr), frozenset(wanted))
    except MalformedCloudError as err:
        _rejected(result, err)
        return ()
    result.estimates += bool(answer.outputs)
    return answer.outputs


def _rejected(result: ReplayResult, err: Exception) -> None:
    result.rejected += 1
    result.first_rejection = result.first_rejection or str(err)
