"""Message types as rosbag2 stores them in MCAP: a type's full ``ros2msg`` definition with its
dependencies (rosbag2_cpp's LocalMessageDefinitionSource), its RIHS01 type hash, the schema
record (:class:`MessageSchema`); and :class:`BagError`, the one error of ``face_filter.io.bag``."""

from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path
from typing import NamedTuple

_DEFINITION_SEPARATOR = "=" * 80
_PRIMITIVE_TYPES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)
# rmw's RMW_DURATION_INFINITE as rosbag2 records it for deadline, lifespan and lease duration.


class BagError(ValueError):
    """A path that is not a readable bag, corrupt bag data, or a misuse of the writer."""


class MessageSchema(NamedTuple):
    """An MCAP schema: its encoding (``ros2msg``, ``ros2idl``) and its text as bytes."""

    encoding: str
    data: bytes


@functools.lru_cache(maxsize=None)
def ros2msg_definition(type_name: str) -> str:
    """Full ``ros2msg`` definition of ``type_name`` (``pkg/msg/Type``), as rosbag2 stores it.

    The type's .msg text, then each dependency once, depth first in sorted order per message,
    each as ``\\n`` + 80 ``=`` + ``\\nMSG: pkg/Type\\n`` + its .msg text (rosbag2_cpp's
    LocalMessageDefinitionSource). Raises BagError if a .msg file is not found.
    """
    seen: set[str] = set()

    def with_dependencies(name: str) -> str:
        package, text = _msg_text(name)
        result = text
        for dependency in _msg_dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                result += f"\n{_DEFINITION_SEPARATOR}\nMSG: {dependency}\n"
                result += with_dependencies(dependency)
        return result

    return with_dependencies(type_name)


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """RIHS01 hash of ``type_name`` from the ``share/<pkg>/msg/<Type>.json`` rosidl installs,
    or ``""`` when that file is not there (rosbag2 also accepts an empty hash)."""
    package, _, message = _split_type(type_name)
    for share in _share_dirs():
        path = share / package / "msg" / f"{message}.json"
        if path.is_file():
            hashes = json.loads(path.read_text())["type_hashes"]
            full_name = f"{package}/msg/{message}"
            return next((h["hash_string"] for h in hashes if h["type_name"] == full_name), "")
    return ""


def _split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` as (package, interface kind, type)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise BagError(f"type name {type_name!r} is not of the form pkg/msg/Type")


def _share_dirs() -> list[Path]:
    """``share`` folders to search: each AMENT_PREFIX_PATH entry, then ``sys.prefix``."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return [Path(prefix) / "share" for prefix in (*prefixes, sys.prefix)]


def _msg_text(type_name: str) -> tuple[str, str]:
    """(package, text of the .msg file) for ``type_name``."""
    package, kind, message = _split_type(type_name)
    for share in _share_dirs():
        path = share / package / kind / f"{message}.msg"
        if path.is_file():
            return package, path.read_text()
    raise BagError(f"no .msg file for {type_name} under {[str(p) for p in _share_dirs()]}")


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Sorted non-primitive field types of a .msg text, package-qualified (``pkg/Type``)."""
    dependencies = set()
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2:
            continue
        base = tokens[0].split("[", 1)[0].split("<=", 1)[0]
        if base not in _PRIMITIVE_TYPES:
            dependencies.add(base if "/" in base else f"{package}/{base}")
    return sorted(dependencies)
