"""The nodes' ROS API as Markdown tables, generated from the code, and the Markdown files that
carry them.

Each node's block lists its subscribed and published topics (name, type, what), its services and
its parameters. The parameter rows are the nodes' own tables, the ones they declare and that
``config/face_filter.yaml`` mirrors (``test_config_sections``): the landmark filter nodes'
:func:`~face_filter.pipeline.landmarks.landmark_params`, ``head_pose_node``'s
:func:`~face_filter.pipeline.head_pose.head_pose_params`, the publisher's ``PUBLISHER_SPECS`` and
the evaluator's ``EVALUATOR_SPECS``. Topic names come from the modules' constants where they
have one. Nothing here starts rclpy.

A block sits between ``<!-- ros-api:NODE:begin -->`` and ``<!-- ros-api:NODE:end -->`` in
``docs/DESIGN.md``, the one place the tables are kept (the README links to it);
:func:`update_text` rewrites every block of a text, and ``python -m face_filter.nodes.ros_api_doc``
rewrites the file (``--check``: exit code 1 and the names of the files that differ, writing
nothing). ``test/unit/test_docs_in_sync.py`` fails when a
committed block differs from what this module generates.

Columns of a parameter table: name; ROS type (the default's Python type: ``float`` double,
``int`` integer, ``bool`` bool, ``str`` string, ``list`` string array); default; unit (the unit
the description names after its last comma, e.g. ``…, m/s``; "—" for none); accepted values
(an inclusive range or the choices); ``read-only`` (fixed at start-up) or ``live``
(``ros2 param set``); the description.

Examples
--------
>>> "ros-api:head_pose_node:begin" in update_text(
...     "<!-- ros-api:head_pose_node:begin -->\\n<!-- ros-api:head_pose_node:end -->\\n")
True
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from face_filter.core.faces import face_topic
from face_filter.nodes.common import FILTERED_SUBSCRIBERS_KEY
from face_filter.nodes.evaluator import EVALUATOR_SPECS, MSE_TOPIC, TRUTH_TOPIC
from face_filter.nodes.faces import output_names
from face_filter.nodes.landmark_detector_node import DETECTOR_SPECS
from face_filter.nodes.lifecycle import AUTOSTART
from face_filter.nodes.publisher import PUBLISHER_SPECS
from face_filter.pipeline.head_pose import INPUT_TOPICS, head_pose_params
from face_filter.pipeline.landmarks import ESTIMATE_FIELDS, INPUT_TOPIC, landmark_params
from face_filter.pipeline.parameters import Param

REPO_ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = ("docs/DESIGN.md",)
CLOUD = "sensor_msgs/PointCloud2"
DIAGNOSTICS = "diagnostic_msgs/DiagnosticArray"
POSE = "geometry_msgs/PoseWithCovarianceStamped"
TRANSFORM = "geometry_msgs/TransformStamped"
TRIGGER = "std_srvs/Trigger"
UNITS = (
    "m",
    "s",
    "m/s",
    "m/s^2",
    "m^2",
    "rad/s",
    "rad/s^2",
    "px",
    "Hz",
    "mm",
    "frames",
    "messages",
    "dimensionless",
)
ROS_TYPES = {bool: "bool", int: "integer", float: "double", str: "string", list: "string[]"}
# a unit after a comma, ending the description or followed by ";" or " (": not "Hz per (m/s)", nor
# the "px" of "(u, v, px)"
_UNIT = re.compile(r",\s*(" + "|".join(re.escape(u) for u in UNITS) + r")(?=$|;|\s\()")
_BLOCK = re.compile(
    r"(<!-- ros-api:(?P<node>[a-z_]+):begin -->\n)(?P<body>.*?)(<!-- ros-api:(?P=node):end -->)",
    re.DOTALL,
)


@dataclass(frozen=True)
class Topic:
    """One topic or service of a node: its name, type and what it carries."""

    name: str
    type: str
    text: str


@dataclass(frozen=True)
class NodeApi:
    """A node's (or a family of nodes') ROS API: topics, services, parameter tables.

    ``tables`` maps executable names to their parameter rows; when it holds several (the landmark
    filter nodes), a parameter whose default differs between them shows each one."""

    subscribed: tuple[Topic, ...]
    published: tuple[Topic, ...]
    services: tuple[Topic, ...]
    tables: dict[str, tuple[Param, ...]]
    note: str = ""


def _faces_note(inputs: Sequence[str], outputs: Sequence[str]) -> str:
    example = face_topic("/humans/faces", "<id>", outputs[0])
    subscribed = " or ".join(f"`<faces_namespace>/<id>/{topic}`" for topic in inputs)
    return (
        f"Topic names are relative (remappable) with `face_id_source` `none`. With `namespace` "
        f"the node subscribes to every {subscribed} it discovers; with "
        f"`namespace` or `frame_id` each face `<id>` publishes under `<faces_namespace>/<id>/` "
        f"(e.g. `{example}`)."
    )


def node_apis() -> dict[str, NodeApi]:
    """Every node's API, keyed by the block name used in the Markdown markers."""
    landmarks, head_pose, transform = output_names("none", "/humans/faces", "0")
    diagnostics = Topic(
        "/diagnostics",
        DIAGNOSTICS,
        "one status per `diagnostics_period_s` (keys in docs/DESIGN.md › Diagnostics; one face: "
        f"`{FILTERED_SUBSCRIBERS_KEY}`)",
    )
    reset = Topic("~/reset", TRIGGER, "forget every face's state; the next message initialises it")
    estimate = ", ".join(ESTIMATE_FIELDS)
    filters = NodeApi(
        subscribed=(Topic(INPUT_TOPIC, CLOUD, "measured landmarks x, y, z (m), FLOAT32"),),
        published=(
            Topic(
                landmarks,
                CLOUD,
                f"estimate {estimate} (m, m²), header of the measurement it answers",
            ),
            diagnostics,
        ),
        services=(reset,),
        tables={
            "filter_node": landmark_params(None),
            "ekf_node": landmark_params("ekf"),
            "ukf_node": landmark_params("ukf"),
        },
        note=_faces_note((INPUT_TOPIC,), (landmarks,)),
    )
    pose = NodeApi(
        subscribed=(
            Topic(INPUT_TOPICS["rigid_head_3d"], CLOUD, "`model` rigid_head_3d: x, y, z (m)"),
            Topic(INPUT_TOPICS["rigid_head_2d"], CLOUD, "`model` rigid_head_2d: u, v (px)"),
            Topic(
                "`camera.info_topic`",
                "sensor_msgs/CameraInfo",
                "`model` rigid_head_2d: the camera's K, sensor-data QoS (`camera.*` until one "
                "arrives, said once)",
            ),
            Topic(
                "/humans/faces/tracked",
                "hri_msgs/IdsList",
                "`hri.input`: the faces to follow (a face leaving the list is retired)",
            ),
            Topic(
                "/humans/faces/<id>/landmarks",
                "hri_msgs/FacialLandmarks",
                "`hri.input`: 70 normalised points, c = 0 not seen",
            ),
        ),
        published=(
            Topic(
                landmarks,
                CLOUD,
                f"the landmarks rebuilt from the pose, R m_i + T: {estimate} (m, m²)",
            ),
            Topic(
                head_pose,
                POSE,
                "head pose in the camera frame; covariance 6×6 row-major on (x, y, z, rotX, rotY, "
                "rotZ)",
            ),
            Topic(
                transform,
                TRANSFORM,
                "camera frame ← `face_<id>` (REP-155's with `hri.rep155_pose`)",
            ),
            Topic(
                "/tf",
                "tf2_msgs/TFMessage",
                "`broadcast_tf`: REP-155 `<hri.frame_prefix>face_<id>` (sellion, x forward, z up) "
                "and `gaze_<id>`",
            ),
            Topic(
                "/humans/faces/<id>/landmarks_filtered",
                "hri_msgs/FacialLandmarks",
                "70-point face model: the filtered landmarks (`hri.landmarks_topic`)",
            ),
            Topic(
                "/humans/faces/tracked",
                "hri_msgs/IdsList",
                "`hri.publish_tracked`: the faces with a pose",
            ),
            diagnostics,
        ),
        services=(reset,),
        tables={"head_pose_node": head_pose_params()},
        note=_faces_note(tuple(INPUT_TOPICS.values()), (landmarks, head_pose, transform)),
    )
    publisher = NodeApi(
        subscribed=(),
        published=(
            Topic("landmarks/ground_truth", CLOUD, "true landmarks x, y, z (m)"),
            Topic("landmarks/measured", CLOUD, "truth + Gaussian noise `noise_std` (m)"),
            Topic(
                "landmarks/measured_2d",
                CLOUD,
                "with `publish_2d`: pinhole projections u, v (px) + noise `pixel_noise_std`",
            ),
        ),
        services=(),
        tables={"publisher_node": PUBLISHER_SPECS},
    )
    evaluator = NodeApi(
        subscribed=(
            Topic(TRUTH_TOPIC, CLOUD, "ground truth"),
            Topic("`measured_topic`", CLOUD, "scored as the raw baseline"),
            Topic("each of `estimate_topics`", CLOUD, "scored estimates"),
        ),
        published=(
            Topic(
                MSE_TOPIC,
                DIAGNOSTICS,
                "one message per (topic, frame) match: `mse_mm2`, `rmse_mm`, `frame`, `stamp_ns`",
            ),
        ),
        services=(),
        tables={"evaluator_node": EVALUATOR_SPECS},
    )
    detector = NodeApi(
        subscribed=(
            Topic(
                "`image_topic`",
                "sensor_msgs/Image",
                "with `source` topic: frames to detect on (best effort, newest frame wins)",
            ),
            Topic(
                "`camera_info_topic`",
                "sensor_msgs/CameraInfo",
                "with `source` topic: the camera's intrinsics (default: beside `image_topic`)",
            ),
        ),
        published=(
            Topic(
                "`camera_info_topic` (file, camera:N) or ~/camera_info",
                "sensor_msgs/CameraInfo",
                "the intrinsics used, per frame, as `publish_camera_info` says",
            ),
            Topic(
                "`faces_namespace`/<id>/landmarks/measured",
                CLOUD,
                "per open face id: x, y, z (m, optical frame); NaN where unseen",
            ),
            Topic(
                "`faces_namespace`/<id>/landmarks/measured_2d",
                CLOUD,
                "per open face id: u, v (px); NaN where unseen",
            ),
            Topic(
                "`faces_namespace`/tracked",
                "hri_msgs/IdsList",
                "the open face ids, when hri_msgs is installed",
            ),
            Topic(
                "/diagnostics",
                "diagnostic_msgs/DiagnosticArray",
                "every `diagnostics_period_s`: image and frame rates, drops, face-mesh time",
            ),
        ),
        services=(),
        tables={"landmark_detector_node": DETECTOR_SPECS},
    )
    return {
        "filter_node": managed(filters),
        "head_pose_node": managed(pose),
        "publisher_node": managed(publisher),
        "evaluator_node": managed(evaluator),
        "landmark_detector_node": managed(detector),
    }


def managed(api: NodeApi) -> NodeApi:
    """``api`` of a managed node (:mod:`face_filter.nodes.lifecycle`): with the lifecycle
    services and the ``autostart`` row."""
    services = (
        Topic(
            "~/change_state",
            "lifecycle_msgs/ChangeState",
            "lifecycle transition: configure, activate, deactivate, cleanup, shutdown "
            "(docs/DESIGN.md › Lifecycle)",
        ),
        Topic("~/get_state", "lifecycle_msgs/GetState", "the current lifecycle state"),
    )
    return replace(
        api,
        services=(*api.services, *services),
        tables={name: (*rows, AUTOSTART) for name, rows in api.tables.items()},
    )


def _escape(text: str) -> str:
    """Text safe in a Markdown table cell (pipes, emphasis marks, HTML brackets)."""
    return text.replace("|", "\\|").replace("*", "\\*").replace("<", "&lt;").replace(">", "&gt;")


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, list):
        return "`[" + ", ".join(value) + "]`"
    if isinstance(value, str):
        # quoted when YAML would read the bare text as something else ("", "0")
        return f"`{value}`" if isinstance(yaml.safe_load(value), str) else f'`"{value}"`'
    return f"`{value!r}`"


def unit(row: Param) -> str:
    """The unit named in ``row``'s description after its last comma (module docstring)."""
    found = _UNIT.findall(row.description)
    return found[-1] if found else "—"


def accepted(row: Param) -> str:
    """The range or the choices of ``row``."""
    if row.choices:
        return ", ".join(f"`{c}`" for c in row.choices)
    if row.low is not None:
        return f"[{row.low}, {row.high}]"
    return "—"


def parameter_table(tables: dict[str, tuple[Param, ...]]) -> str:
    """The Markdown parameter table of one node (or family, :class:`NodeApi`)."""
    names = list(tables)
    first = tables[names[0]]
    lines = [
        "| Parameter | Type | Default | Unit | Accepted | Change | Description |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in first:
        defaults = {
            name: {r.name: r for r in rows}[row.name].default for name, rows in tables.items()
        }
        if len({repr(v) for v in defaults.values()}) > 1:
            default = "; ".join(f"{_value(v)} ({name})" for name, v in defaults.items())
        else:
            default = _value(row.default)
        text = row.description + (f" ({row.constraints})" if row.constraints else "")
        lines.append(
            f"| `{row.name}` | {ROS_TYPES[type(row.default)]} | {default} | {unit(row)} | "
            f"{_escape(accepted(row))} | {'read-only' if row.read_only else 'live'} | "
            f"{_escape(text)} |"
        )
    return "\n".join(lines)


def _topic_table(title: str, topics: Sequence[Topic]) -> list[str]:
    if not topics:
        return []
    lines = [f"{title}:", "", "| Name | Type | Content |", "|---|---|---|"]
    for topic in topics:
        name = topic.name if topic.name.startswith("`") or " " in topic.name else f"`{topic.name}`"
        lines.append(f"| {name} | `{topic.type}` | {topic.text} |")
    return lines + [""]


def render(node: str) -> str:
    """The generated block of ``node`` (a key of :func:`node_apis`), without its markers."""
    api = node_apis()[node]
    lines = [
        "<!-- generated by python -m face_filter.nodes.ros_api_doc; do not edit by hand -->",
        "",
    ]
    lines += _topic_table("Subscribed topics", api.subscribed)
    lines += _topic_table("Published topics", api.published)
    lines += _topic_table("Services", api.services)
    if api.note:
        lines += [api.note, ""]
    lines += [f"Parameters ({', '.join(f'`{name}`' for name in api.tables)}):", ""]
    lines += [parameter_table(api.tables), ""]
    return "\n".join(lines)


def update_text(text: str) -> str:
    """``text`` with every ``ros-api:NODE`` block replaced by :func:`render` (NODE); an unknown
    NODE is a ValueError."""
    known = node_apis()

    def block(match: re.Match[str]) -> str:
        node = match.group("node")
        if node not in known:
            raise ValueError(f"unknown ros-api block {node!r}; known: {', '.join(known)}")
        return match.group(1) + render(node) + match.group(4)

    return _BLOCK.sub(block, text)


def main(argv: Sequence[str] | None = None) -> int:
    """Rewrite the blocks of ``DOCUMENTS`` (``--check``: compare only)."""
    parser = argparse.ArgumentParser(prog="python -m face_filter.nodes.ros_api_doc")
    parser.add_argument(
        "--check", action="store_true", help="report files out of date, write none"
    )
    parser.add_argument("--root", type=Path, default=REPO_ROOT, help="repository root")
    args = parser.parse_args(argv)
    stale = []
    for name in DOCUMENTS:
        path = args.root / name
        text = path.read_text()
        new = update_text(text)
        if new != text:
            stale.append(name)
            if not args.check:
                path.write_text(new)
    if stale:
        verb = "out of date" if args.check else "updated"
        print(f"{verb}: {', '.join(stale)}", file=sys.stderr)
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
