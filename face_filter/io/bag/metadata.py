"""``metadata.yaml`` of a rosbag2 folder (version 9) and the offered-QoS YAML of its topics:
written as rosbag2 Jazzy lays them out (block style, keys in rosbag2's order, no aliases, replaced
atomically), read back checked to be uncompressed MCAP."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from face_filter.io.bag.schema import BagError

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
STORAGE_IDENTIFIER = "mcap"
_INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}


def offered_qos_yaml(
    *,
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 100,
) -> str:
    """One offered QoS profile as rosbag2 (metadata version 9) serialises it, for ``add_topic``.

    Policies are rmw's lower-case names (``reliable``/``best_effort``, ``volatile``/
    ``transient_local``, ``keep_last``/``keep_all``); durations are infinite.
    """
    profile = {
        "history": history,
        "depth": depth,
        "reliability": reliability,
        "durability": durability,
        "deadline": _INFINITE_DURATION,
        "lifespan": _INFINITE_DURATION,
        "liveliness": "automatic",
        "liveliness_lease_duration": _INFINITE_DURATION,
        "avoid_ros_namespace_conventions": False,
    }
    return dump_yaml([profile])


def parse_qos(qos_yaml: str) -> list[dict[str, Any]]:
    """The list of QoS profiles in a serialised ``offered_qos_profiles`` string."""
    try:
        profiles = yaml.safe_load(qos_yaml) if qos_yaml.strip() else []
    except yaml.YAMLError as err:
        raise BagError(f"offered_qos_profiles is not YAML: {err}") from None
    if not isinstance(profiles, list):
        raise BagError(f"offered_qos_profiles must be a YAML list, got {qos_yaml!r}")
    return profiles


@dataclass
class TopicEntry:
    """What metadata.yaml needs about one topic, and its MCAP channel id."""

    type_name: str
    serialization_format: str
    qos_profiles: list[dict[str, Any]]
    type_hash: str
    channel_id: int
    message_count: int = 0


class FileSpan(NamedTuple):
    """One MCAP file of a bag for metadata.yaml: its name, first and last log time (None: no
    messages) and message count."""

    name: str
    start_ns: int | None
    end_ns: int | None
    message_count: int


def _time_range(start_ns: int | None, end_ns: int | None) -> dict[str, dict[str, int]]:
    """``starting_time`` and ``duration`` as metadata.yaml stores them (0 when empty)."""
    start = start_ns or 0
    return {
        "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": max(0, (end_ns or 0) - start)},
    }


def bagfile_information(topics: dict[str, TopicEntry], files: list[FileSpan]) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (metadata version 9) of ``topics`` stored in
    ``files``."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    whole = _time_range(min(starts, default=None), max(ends, default=None))
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": whole["duration"],
        "starting_time": whole["starting_time"],
        "message_count": sum(t.message_count for t in topics.values()),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": name,
                    "type": t.type_name,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": t.qos_profiles,
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.message_count,
            }
            for name, t in topics.items()
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.name for f in files],
        "files": [
            {
                "path": f.name,
                **_time_range(f.start_ns, f.end_ns),
                "message_count": f.message_count,
            }
            for f in files
        ],
        "custom_data": {},
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_yaml(folder: Path, metadata: dict[str, Any]) -> None:
    """Replace ``folder/metadata.yaml`` atomically (temp file, fsync, rename); a write that fails
    (a full disk) leaves the previous one and no temp file."""
    final = folder / "metadata.yaml"
    temp = final.with_suffix(".yaml.tmp")
    try:
        with temp.open("w") as stream:
            stream.write(dump_yaml({"rosbag2_bagfile_information": metadata}))
            stream.flush()
            os.fsync(stream.fileno())
    except OSError:
        temp.unlink(missing_ok=True)
        raise
    temp.replace(final)


class _PlainDumper(yaml.SafeDumper):
    """SafeDumper that repeats shared values instead of writing YAML anchors and aliases."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def dump_yaml(data: Any) -> str:
    """Block-style YAML, keys in insertion order, no aliases: laid out as rosbag2 writes it."""
    return yaml.dump(data, Dumper=_PlainDumper, sort_keys=False, default_flow_style=False)


def read_metadata(metadata_path: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of a metadata.yaml, checked to be uncompressed MCAP."""
    try:
        info = yaml.safe_load(metadata_path.read_text())["rosbag2_bagfile_information"]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, TypeError, KeyError) as err:
        reason = " ".join(str(err).split())  # YAML errors span lines; one line for the user
        raise BagError(f"{metadata_path} is not rosbag2 metadata: {reason}") from None
    if not isinstance(info, dict):
        raise BagError(f"{metadata_path} is not rosbag2 metadata: {info!r}")
    if info.get("storage_identifier") != STORAGE_IDENTIFIER:
        raise BagError(
            f"{metadata_path}: storage {info.get('storage_identifier')!r} "
            f"is not supported, only {STORAGE_IDENTIFIER!r}"
        )
    if str(info.get("compression_mode") or "").lower() not in ("", "none"):
        raise BagError(
            f"{metadata_path}: compressed bags are not supported "
            f"({info.get('compression_mode')}/{info.get('compression_format')})"
        )
    return info
